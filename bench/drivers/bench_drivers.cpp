// gap-bench drivers: what the drivers cost and what the buses allow. One JSON object.
//  - CAN: MIT encode + decode of a 7-actuator cycle (pure codec), the driver's compute per
//    cycle with an in-process loopback backend (no syscalls), and full driver cycles
//    against the MIT bus emulator over a socketpair (emulator in its own thread): the
//    driver's own share = cycle time minus the time blocked waiting for replies.
//  - Gravity compensation: RNE g(q) alone (random poses) and the driver's compute per cycle
//    with gravity.compensation on vs off, alternating repeats (best and median of each).
//  - Serial: 7 Dynamixel servos at 4 Mbit/s against the emulator on a pty, with the
//    emulator waiting out the wire time of each exchange (so the pty does not flatter the
//    result), cycles run back to back: achieved rate next to the theoretical bus-time limit.
#include <sys/socket.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <thread>
#include <vector>

#include "emu/dynamixel_bus_emulator.hpp"
#include "emu/mit_bus_emulator.hpp"
#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/dynamics.hpp"
#include "gap/common/log.hpp"
#include "gap/common/stats.hpp"
#include "gap/drivers/can_backend.hpp"
#include "gap/drivers/driver_config.hpp"
#include "gap/drivers/dynamixel_backend.hpp"

using namespace gap;
using namespace gap::drivers;
using nlohmann::json;

namespace {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

/// A command holding every joint at 0 (the benches move cmd.q), gripper half open.
arm_command_t zero_command(int num_joints, int8_t mode, double kp, double kd) {
  arm_command_t cmd;
  cmd.num_joints = num_joints;
  cmd.mode = mode;
  const auto n = static_cast<size_t>(num_joints);
  cmd.q.assign(n, 0.0);
  cmd.dq.assign(n, 0.0);
  cmd.tau.assign(n, 0.0);
  cmd.kp.assign(n, kp);
  cmd.kd.assign(n, kd);
  cmd.gripper = 0.5;
  return cmd;
}

json bench_codec(int iterations) {
  const mit::ActuatorModel& m = *mit::find_model("AK80-9");
  can_frame tx[7], rx[7];
  mit::Reply r;
  for (int i = 0; i < 7; ++i) {
    r.id = static_cast<uint8_t>(i + 1);
    r.p = 0.1 * i;
    mit::pack_reply(m, 0, r, &rx[i]);
  }
  double sink = 0.0;
  const int64_t t0 = monotonic_us();
  for (int k = 0; k < iterations; ++k) {
    for (int i = 0; i < 7; ++i) {
      const mit::Command c{0.001 * k, 0.5, 40.0, 1.0, 0.1 * i};
      mit::pack_command(m, static_cast<uint32_t>(i + 1), c, &tx[i]);
    }
    for (int i = 0; i < 7; ++i) {
      mit::Reply out;
      mit::unpack_reply(m, rx[i], &out);
      sink += out.p + tx[i].data[1];
    }
  }
  const double us = static_cast<double>(monotonic_us() - t0);
  return {{"actuators", 7}, {"iterations", iterations}, {"encode_decode_ns_per_cycle", us * 1e3 / iterations},
          {"checksum", sink}};
}

json bench_can_cycle(int cycles) {
  const RobotModel model = RobotModel::load(default_robot_path());
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) != 0) return {{"error", "socketpair"}};
  CanDriverConfig c;
  c.safety.probe_cycles = 5;
  c.safety.ramp_s = 0.01;
  c.safety.command_expiry_ms = 1e4;
  c.reply_timeout_us = 20000;
  std::vector<emu::EmuActuator> acts;
  for (int i = 0; i < model.num_joints(); ++i) {
    c.can_id.push_back(i + 1);
    emu::EmuActuator a;
    a.can_id = static_cast<uint32_t>(i + 1);
    a.model = *mit::find_model("AK80-9");
    acts.push_back(a);
  }
  c.model = {"AK80-9"};
  c.gripper = true;  // 6 joints + gripper = 7 actuators
  c.gripper_can_id = 7;
  emu::EmuActuator g;
  g.can_id = 7;
  g.model = *mit::find_model("AK60-6");
  acts.push_back(g);
  emu::MitBusEmulator bus(acts);
  bus.attach(sv[1]);
  std::thread t([&] { bus.serve(); });
  auto driver = make_can_driver(c, model, "bench", CanTransport::from_fd(sv[0], "socketpair"));
  int64_t now = 1000;
  for (int k = 0; k < 500 && driver->driver_state() != DriverState::kEnabled; ++k) driver->cycle(now += 1000);
  arm_command_t cmd = zero_command(model.num_joints(), arm_command_t::MODE_POSITION, 0.0, 0.0);
  const auto n = static_cast<size_t>(cmd.num_joints);
  std::vector<double> total, own;
  total.reserve(static_cast<size_t>(cycles));
  own.reserve(static_cast<size_t>(cycles));
  for (int k = 0; k < cycles; ++k) {
    for (size_t i = 0; i < n; ++i) cmd.q[i] = 0.1 * std::sin(0.002 * k + static_cast<double>(i));
    cmd.seq = k;
    const int64_t t0 = monotonic_us();
    driver->set_command(cmd, now);
    driver->cycle(now += 1000);
    const double dt = static_cast<double>(monotonic_us() - t0);
    total.push_back(dt);
    own.push_back(std::max(0.0, dt - driver->last_wait_us()));
  }
  const bool enabled = driver->driver_state() == DriverState::kEnabled;
  bus.stop();
  t.join();
  double mean_own = 0.0;
  for (double v : own) mean_own += v;
  mean_own /= static_cast<double>(own.size());
  // Classical CAN, 8 data bytes: 111 bits plus up to 24 stuff bits a frame.
  const double frames = 14.0;
  return {{"actuators", 7},
          {"cycles", cycles},
          {"enabled", enabled},
          {"cycle_us_median", percentile(total, 0.5)},
          {"cycle_us_p99", percentile(total, 0.99)},
          {"driver_own_us_mean", mean_own},
          {"driver_own_us_median", percentile(own, 0.5)},
          {"driver_own_us_p99", percentile(own, 0.99)},
          {"driver_own_budget_us", 50.0},
          {"driver_own_within_budget", percentile(own, 0.5) <= 50.0},
          {"bus_time_us_at_1mbit_min", frames * 111.0},
          {"bus_time_us_at_1mbit_worst", frames * 135.0},
          {"note", "socketpair + emulator thread; a real 1 Mbit/s bus needs 1.55-1.89 ms for 7 request/reply pairs"}};
}

/// A backend with no I/O: each command frame is packed, "received" by an ideal actuator
/// (decoded, followed exactly), answered with a packed reply and decoded: the driver's
/// compute per cycle (safety layer + codec + forward kinematics) without any syscall.
class LoopbackBackend final : public Backend {
 public:
  explicit LoopbackBackend(int n) : n_(n) {}
  int num_actuators() const noexcept override { return n_; }
  void power_on(ActuatorFeedback* fb, BusReport*) noexcept override { answer(nullptr, fb); }
  void engage(const ActuatorCommand*, BusReport*) noexcept override {}
  void power_off(ActuatorFeedback* fb, BusReport*) noexcept override { answer(nullptr, fb); }
  void clear_errors(BusReport*) noexcept override {}
  void exchange(const ActuatorCommand* cmd, bool powered, ActuatorFeedback* fb, BusReport* r) noexcept override {
    answer(powered ? cmd : nullptr, fb);
    r->tx_frames += n_;
    r->rx_frames += n_;
  }
  const char* kind() const noexcept override { return "can"; }
  std::string bus_name() const override { return "loopback"; }

 private:
  void answer(const ActuatorCommand* cmd, ActuatorFeedback* fb) noexcept {
    const mit::ActuatorModel& m = *mit::find_model("AK80-9");
    for (int i = 0; i < n_; ++i) {
      can_frame f{};
      if (cmd != nullptr) {
        mit::pack_command(m, static_cast<uint32_t>(i + 1), {cmd[i].q, cmd[i].dq, cmd[i].kp, cmd[i].kd, cmd[i].tau}, &f);
        mit::Command c;
        mit::unpack_command(m, f, &c);
        q_[i] = c.p;
      }
      mit::Reply rep;
      rep.id = static_cast<uint8_t>(i + 1);
      rep.p = q_[i];
      mit::pack_reply(m, 0, rep, &f);
      mit::unpack_reply(m, f, &rep);
      fb[i].valid = true;
      fb[i].q = rep.p;
      fb[i].dq = rep.v;
      fb[i].tau = rep.tau;
      fb[i].error = rep.error;
    }
  }
  int n_;
  double q_[kMaxActuators] = {};
};

json bench_driver_compute(int cycles) {
  const RobotModel model = RobotModel::load(default_robot_path());
  DriverSettings s;
  s.probe_cycles = 5;
  s.ramp_s = 0.01;
  s.command_expiry_s = 1e4;
  s.joints.resize(static_cast<size_t>(model.num_joints()));
  apply_robot_limits(model, &s);
  s.has_gripper = true;
  ArmDriver driver(model, s, std::make_unique<LoopbackBackend>(model.num_joints() + 1));
  int64_t now = 1000;
  for (int k = 0; k < 100; ++k) driver.cycle(now += 1000);
  arm_command_t cmd = zero_command(model.num_joints(), arm_command_t::MODE_IMPEDANCE, 50.0, 1.0);
  const auto n = static_cast<size_t>(cmd.num_joints);
  std::vector<double> us;
  us.reserve(static_cast<size_t>(cycles));
  for (int k = 0; k < cycles; ++k) {
    for (size_t i = 0; i < n; ++i) cmd.q[i] = 0.1 * std::sin(0.002 * k + static_cast<double>(i));
    const int64_t t0 = monotonic_us();
    driver.set_command(cmd, now);
    driver.cycle(now += 1000);
    us.push_back(static_cast<double>(monotonic_us() - t0));
  }
  double mean = 0.0;
  for (double v : us) mean += v;
  mean /= static_cast<double>(us.size());
  // Batched: the clock's 1 us resolution is coarse for a cycle this short.
  const int64_t b0 = monotonic_us();
  for (int k = 0; k < cycles; ++k) {
    cmd.q[0] = 0.1 * std::sin(0.002 * k);
    driver.set_command(cmd, now);
    driver.cycle(now += 1000);
  }
  const double batched_ns = static_cast<double>(monotonic_us() - b0) * 1e3 / cycles;
  return {{"actuators", 7},
          {"cycles", cycles},
          {"enabled", driver.driver_state() == DriverState::kEnabled},
          {"cycle_ns_mean_batched", batched_ns},
          {"cycle_us_mean", mean},
          {"cycle_us_median", percentile(us, 0.5)},
          {"cycle_us_p99", percentile(us, 0.99)},
          {"note", "ArmDriver::cycle with an in-process backend (pack, decode, reply, decode): no syscalls"}};
}

/// One batch of `cycles` driver cycles following a moving MODE_POSITION command: ns a cycle.
double batch_ns(ArmDriver& driver, arm_command_t& cmd, int64_t* now, int cycles, int* k) {
  const int64_t b0 = monotonic_us();
  for (int c = 0; c < cycles; ++c, ++*k) {
    cmd.q[1] = 0.1 * std::sin(0.002 * *k);
    driver.set_command(cmd, *now);
    driver.cycle(*now += 1000);
  }
  return static_cast<double>(monotonic_us() - b0) * 1e3 / cycles;
}

json best_median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return {{"best", v.front()}, {"median", percentile(v, 0.5)}};
}

json bench_gravity(int cycles, int repeats) {
  const RobotModel model = RobotModel::load(default_robot_path());
  const double cpu0 = process_cpu_seconds();
  // RNE alone over random poses inside the limits.
  const Dynamics dyn(model);
  std::vector<JointVector> poses;
  uint64_t seed = 18;
  for (int k = 0; k < 1024; ++k) {
    JointVector q(model.num_joints());
    for (int i = 0; i < model.num_joints(); ++i) {
      seed = seed * 6364136223846793005ull + 1442695040888963407ull;
      const double u = static_cast<double>(seed >> 11) / 9007199254740992.0;
      q[i] = model.joint(i).limits.lower + u * (model.joint(i).limits.upper - model.joint(i).limits.lower);
    }
    poses.push_back(q);
  }
  // gravity() (statics: one forward pass, one backward accumulation) beside the full
  // inverse_dynamics() at zero velocity and acceleration, alternating.
  std::vector<double> rne_ns, full_ns;
  double sink = 0.0;
  const JointVector zero = JointVector::Zero(model.num_joints());
  for (int r = 0; r < repeats; ++r) {
    JointVector g;
    int64_t t0 = monotonic_us();
    for (int k = 0; k < cycles; ++k) {
      dyn.gravity(poses[static_cast<size_t>(k) & 1023u], &g);
      sink += g[1];
    }
    rne_ns.push_back(static_cast<double>(monotonic_us() - t0) * 1e3 / cycles);
    t0 = monotonic_us();
    for (int k = 0; k < cycles; ++k) {
      dyn.inverse_dynamics(poses[static_cast<size_t>(k) & 1023u], zero, zero, &g);
      sink += g[1];
    }
    full_ns.push_back(static_cast<double>(monotonic_us() - t0) * 1e3 / cycles);
  }
  // The driver's compute per cycle, with and without, alternating.
  auto make = [&](bool gravity) {
    DriverSettings s;
    s.probe_cycles = 5;
    s.ramp_s = 0.01;
    s.command_expiry_s = 1e4;
    s.joints.resize(static_cast<size_t>(model.num_joints()));
    apply_robot_limits(model, &s);
    s.has_gripper = true;
    s.gravity_compensation = gravity;
    auto d = std::make_unique<ArmDriver>(model, s, std::make_unique<LoopbackBackend>(model.num_joints() + 1));
    int64_t now = 1000;
    for (int k = 0; k < 100; ++k) d->cycle(now += 1000);
    return d;
  };
  auto on = make(true), off = make(false);
  arm_command_t cmd = zero_command(model.num_joints(), arm_command_t::MODE_POSITION, 0.0, 0.0);
  cmd.q = {0.0, 0.5, -0.9, 0.0, -0.6, 0.0};
  int64_t now_on = 200000, now_off = 200000;
  int k_on = 0, k_off = 0;
  std::vector<double> with_ns, without_ns;
  for (int r = 0; r < repeats; ++r) {
    with_ns.push_back(batch_ns(*on, cmd, &now_on, cycles, &k_on));
    without_ns.push_back(batch_ns(*off, cmd, &now_off, cycles, &k_off));
  }
  const json with = best_median(with_ns), without = best_median(without_ns);
  return {{"joints", model.num_joints()},
          {"cycles_per_repeat", cycles},
          {"repeats", repeats},
          {"rne_gravity_ns", best_median(rne_ns)},
          {"rne_full_at_rest_ns", best_median(full_ns)},
          {"driver_cycle_ns_with_gravity", with},
          {"driver_cycle_ns_without_gravity", without},
          {"driver_cycle_added_ns_median", with["median"].get<double>() - without["median"].get<double>()},
          {"enabled", on->driver_state() == DriverState::kEnabled && off->driver_state() == DriverState::kEnabled},
          {"cpu_s", process_cpu_seconds() - cpu0},
          {"checksum", sink},
          {"note", "ArmDriver::cycle on the loopback backend (no syscalls), MODE_POSITION with kp 30 at the "
                   "loaded pose; gravity adds one RNE of the measured pose a cycle"}};
}

json bench_serial(int cycles, bool simulate_wire) {
  const RobotModel model = RobotModel::load(default_robot_path());
  emu::DynamixelEmulatorOptions opt;
  opt.baud = simulate_wire ? 4000000 : 0;
  std::vector<emu::EmuServo> servos;
  for (int i = 1; i <= 7; ++i) servos.push_back({static_cast<uint8_t>(i), 0.0});
  emu::DynamixelBusEmulator bus(servos, opt);
  SerialDriverConfig c;
  c.port = bus.open_pty();
  c.baud = 4000000;
  c.safety.probe_cycles = 5;
  c.safety.ramp_s = 0.01;
  c.safety.command_expiry_ms = 1e4;
  c.reply_timeout_us = 20000;
  c.retry_timeout_us = 20000;
  for (int i = 0; i < model.num_joints(); ++i) c.id.push_back(i + 1);
  c.gripper = true;
  c.gripper_id = 7;
  std::thread t([&] { bus.serve(); });
  auto driver = make_serial_driver(c, model, "bench");
  int64_t now = 1000;
  for (int k = 0; k < 500 && driver->driver_state() != DriverState::kEnabled; ++k) driver->cycle(now += 1000);
  const size_t wire_bytes = dynamic_cast<DynamixelBackend&>(driver->backend()).cycle_wire_bytes();
  std::vector<double> own;
  own.reserve(static_cast<size_t>(cycles));
  const int64_t t0 = monotonic_us();
  for (int k = 0; k < cycles; ++k) {
    const int64_t c0 = monotonic_us();
    driver->cycle(now += 1000);
    own.push_back(std::max(0.0, static_cast<double>(monotonic_us() - c0) - driver->last_wait_us()));
  }
  const double elapsed_s = static_cast<double>(monotonic_us() - t0) * 1e-6;
  const auto& st = driver->status(now);
  const bool enabled = driver->driver_state() == DriverState::kEnabled;
  bus.stop();
  t.join();
  const double wire_us = serial_wire_time_us(wire_bytes, 4000000);
  return {{"servos", 7},
          {"baud", 4000000},
          {"emulator_simulates_wire_time", simulate_wire},
          {"cycles", cycles},
          {"enabled", enabled},
          {"achieved_hz", static_cast<double>(cycles) / elapsed_s},
          {"wire_bytes_per_cycle", wire_bytes},
          {"theoretical_bus_time_us", wire_us},
          {"theoretical_max_hz", 1e6 / wire_us},
          {"driver_own_us_median", percentile(own, 0.5)},
          {"missing_replies", st.missing_replies},
          {"crc_errors", st.crc_errors},
          {"note", "8N1 (10 bits a byte), return delay 0, no USB latency: a U2D2 / FTDI adapter adds ~0.1-1 ms a "
                   "turnaround unless its latency timer is 1 ms or low_latency is set"}};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench drivers: MIT CAN codec and driver cycle cost; Dynamixel cycle rate at 4 Mbit/s", "gap-bench drivers"};
  int codec_iterations = 200000;
  int can_cycles = 5000;
  int serial_cycles = 2000;
  app.add_option("--codec-iterations", codec_iterations)->capture_default_str();
  app.add_option("--can-cycles", can_cycles)->capture_default_str();
  app.add_option("--serial-cycles", serial_cycles)->capture_default_str();
  return gap::run_main(app, argc, argv, [&] {
    set_log_level(LogLevel::kWarn);
    json out;
    out["benchmark"] = "drivers";
    out["can_codec"] = bench_codec(codec_iterations);
    out["can_driver_compute"] = bench_driver_compute(can_cycles * 4);
    out["gravity"] = bench_gravity(can_cycles * 4, 9);
    out["can_cycle"] = bench_can_cycle(can_cycles);
    out["serial_4mbit"] = bench_serial(serial_cycles, true);
    out["serial_pty_only"] = bench_serial(serial_cycles, false);
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  });
}
