#pragma once
// Test fixtures: a real driver against a real emulator over a real socketpair / pty, with
// the emulator in its own thread and the driver cycle stepped explicitly with a synthetic
// clock (1 ms a cycle), so results depend on counts, not on wall-clock luck.

#include <sys/socket.h>

#include <gap/arm_command_t.hpp>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "emu/dynamixel_bus_emulator.hpp"
#include "emu/mit_bus_emulator.hpp"
#include "gap/common/dynamics.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/drivers/can_backend.hpp"
#include "gap/drivers/driver_config.hpp"
#include "gap/drivers/dynamixel_backend.hpp"

namespace gap::drivers::testing {

inline RobotModel gap6() { return RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml"); }

/// Generous deadlines: a VM hiccup must not look like a missing reply.
inline constexpr int kReplyTimeoutUs = 200000;

inline SafetyConfig test_safety() {
  SafetyConfig s;
  s.rate_hz = 1000.0;
  s.command_expiry_ms = 20.0;
  s.probe_cycles = 5;
  s.probe_timeout_s = 0.05;
  s.ramp_s = 0.05;
  s.stop_damping_s = 0.02;
  s.max_position_error = 0.3;
  s.stall_s = 0.05;
  s.missing_limit = 5;
  return s;
}

/// Cycling a rig's driver on its own clock (1 ms a cycle): a rig is `struct R : Cycling<R>`
/// with `driver` and `now` (no data here, so the rig's members keep their order).
template <class Rig>
struct Cycling {
  void cycle() {
    Rig& r = static_cast<Rig&>(*this);
    r.now += 1000;
    r.driver->cycle(r.now);
  }
  void cycles(int n) {
    for (int i = 0; i < n; ++i) cycle();
  }
  /// Cycle until the driver is in `state` (at most n cycles). @return whether it got there.
  bool until(DriverState state, int n = 2000) {
    Rig& r = static_cast<Rig&>(*this);
    for (int i = 0; i < n; ++i) {
      if (r.driver->driver_state() == state) return true;
      cycle();
    }
    return r.driver->driver_state() == state;
  }
};

struct CanRig : Cycling<CanRig> {
  RobotModel model = gap6();
  std::unique_ptr<emu::MitBusEmulator> emu;
  std::unique_ptr<ArmDriver> driver;
  std::thread thread;
  int64_t now = 1000000;

  /// gravity: the emulated arm feels gap6's gravity (joint stops at its limits) and the
  /// driver compensates it; otherwise neither does (a weightless arm).
  explicit CanRig(std::vector<double> start = {}, bool gripper = false, std::string model_name = "AK80-9",
                  bool auto_enable = true, bool gravity = false) {
    int sv[2];
    if (::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) != 0) throw std::runtime_error("socketpair");
    CanDriverConfig c;
    c.safety = test_safety();
    c.safety.auto_enable = auto_enable;
    c.gravity.compensation = gravity ? "on" : "off";
    c.reply_timeout_us = kReplyTimeoutUs;
    const int n = model.num_joints();
    std::vector<emu::EmuActuator> acts;
    for (int i = 0; i < n; ++i) {
      c.can_id.push_back(i + 1);
      c.master_id.push_back(0x10 + i + 1);
      emu::EmuActuator a;
      a.can_id = static_cast<uint32_t>(i + 1);
      a.master_id = static_cast<uint32_t>(0x10 + i + 1);
      a.model = *mit::find_model(model_name);
      a.q0 = start.empty() ? 0.0 : start[static_cast<size_t>(i)];
      if (gravity) {
        a.lower = model.joint(i).limits.lower;
        a.upper = model.joint(i).limits.upper;
      }
      acts.push_back(a);
    }
    c.model = {model_name};
    c.joints.kp = std::vector<double>(static_cast<size_t>(n), 40.0);
    c.joints.kd = std::vector<double>(static_cast<size_t>(n), 1.0);
    if (gripper) {
      c.gripper = true;
      c.gripper_can_id = 7;
      c.gripper_master_id = 0x17;
      c.gripper_model = "AK60-6";
      emu::EmuActuator g;
      g.can_id = 7;
      g.master_id = 0x17;
      g.model = *mit::find_model("AK60-6");
      acts.push_back(g);
    }
    emu = std::make_unique<emu::MitBusEmulator>(acts);
    if (gravity) emu->set_gravity(Dynamics(model));
    emu->attach(sv[1]);
    thread = std::thread([this] { emu->serve(); });
    driver = make_can_driver(c, model, "test", CanTransport::from_fd(sv[0], "socketpair"));
  }
  ~CanRig() {
    emu->stop();
    thread.join();
    // Whatever a test did (faults, bad commands), no command beyond the limits reached a
    // joint actuator: position targets inside the robot description, feed-forward torque
    // within the effort limit (plus one quantisation step of the packing).
    for (int i = 0; i < model.num_joints(); ++i) {
      const auto v = emu->view(i);
      const JointLimits& l = model.joint(i).limits;
      CHECK(v.max_abs_p_cmd_enabled <= std::max(std::fabs(l.lower), std::fabs(l.upper)) + 1e-3);
      CHECK(v.max_abs_tau_ff <= l.effort + 0.02);
    }
  }
};

/// A command in answer to the driver's current state.
inline arm_command_t command_for(const arm_state_t& st, int8_t mode, const std::vector<double>& q) {
  static int64_t seq = 0;
  arm_command_t c;
  c.utime = st.utime;
  c.seq = seq++;
  c.state_seq = st.seq;
  c.mode = mode;
  c.num_joints = st.num_joints;
  const auto n = static_cast<size_t>(st.num_joints);
  c.q = q.empty() ? st.q : q;
  c.dq.assign(n, 0.0);
  c.tau.assign(n, 0.0);
  c.kp.assign(n, 0.0);
  c.kd.assign(n, 0.0);
  c.gripper = 0.5;
  return c;
}

struct SerialRig : Cycling<SerialRig> {
  RobotModel model = gap6();
  std::unique_ptr<emu::DynamixelBusEmulator> emu;
  std::unique_ptr<ArmDriver> driver;
  std::thread thread;
  int64_t now = 1000000;

  explicit SerialRig(std::vector<double> start = {}, std::string control = "position",
                     emu::DynamixelEmulatorOptions options = {}) {
    const int n = model.num_joints();
    std::vector<emu::EmuServo> servos;
    SerialDriverConfig c;
    c.safety = test_safety();
    c.reply_timeout_us = kReplyTimeoutUs;
    c.retry_timeout_us = kReplyTimeoutUs;
    c.retries = 1;
    c.control = control;
    c.gravity.compensation = "off";  // the Dynamixel emulator's servos are weightless
    for (int i = 0; i < n; ++i) {
      c.id.push_back(i + 1);
      servos.push_back({static_cast<uint8_t>(i + 1), start.empty() ? 0.0 : start[static_cast<size_t>(i)]});
    }
    c.joints.kp = std::vector<double>(static_cast<size_t>(n), 5.0);
    c.joints.kd = std::vector<double>(static_cast<size_t>(n), 0.2);
    c.gripper = true;
    c.gripper_id = 7;
    servos.push_back({7, 0.0});
    emu = std::make_unique<emu::DynamixelBusEmulator>(servos, options);
    c.port = emu->open_pty();
    c.baud = 4000000;
    thread = std::thread([this] { emu->serve(); });
    driver = make_serial_driver(c, model, "test");
  }
  ~SerialRig() {
    emu->stop();
    thread.join();
    for (int i = 0; i < model.num_joints(); ++i) {
      const auto v = emu->view(static_cast<uint8_t>(i + 1));
      const JointLimits& l = model.joint(i).limits;
      const double reach = std::max(std::fabs(l.lower), std::fabs(l.upper));
      CHECK(v.max_abs_goal_rad <= reach + dxl::xseries::kPositionRadPerTick);
    }
  }
};

}  // namespace gap::drivers::testing
