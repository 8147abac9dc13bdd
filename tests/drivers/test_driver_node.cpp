// The driver on LCM (memq://, one process): ARM_STATE / DRIVER_STATUS out, ARM_COMMAND and
// ESTOP in; and end to end: gap-servo (ServoNode) + gap-driver-can (DriverNode) + the MIT
// bus emulator track a sequence of POLICY_ACTION chunks.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/estop_t.hpp>

#include <cmath>

#include "driver_fixtures.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/kinematics.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/drivers/driver_node.hpp"

using namespace gap;
using namespace gap::drivers;

namespace {
void publish_estop(LcmNode& node, bool engage) {
  estop_t e;
  e.utime = 0;
  e.seq = 0;
  e.engage = engage;
  e.source = "test";
  e.reason = engage ? "test stop" : "test release";
  node.lcm().publish(channels::kEstop, &e);
}
// gap-servo (ServoNode) on a driver's DriverNode, one memq:// bus, stepped by the driver's
// manual clock: the loop of the e2e tests.
template <class Rig>
struct ServoOnDriver {
  LcmNode lcm{"memq://"};
  Rig& rig;
  ManualClock clock;
  DriverNode driver_node;
  controller::ServoNode servo;
  LatestSubscription<arm_state_t> states;
  Publisher<action_chunk_t> chunks;
  int64_t seq = 0;

  explicit ServoOnDriver(Rig& r)
      : rig(r),
        clock(r.now),
        driver_node(lcm, *r.driver, 10.0, &clock),
        servo(lcm, r.model, servo_config()),
        states(lcm, channels::kArmState),
        chunks(lcm, channels::kPolicyAction) {}

  static controller::ServoConfig servo_config() {
    controller::ServoConfig sc;
    sc.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
    return sc;
  }
  void step() {
    clock.advance_us(1000);
    driver_node.step(clock.now_us());  // ARM_COMMAND of the last state in, cycle, ARM_STATE out
    lcm.handle_pending();              // the servo answers ARM_STATE
    servo.poll(monotonic_us());
  }
  /// A chunk of 10 steps at dt 0.1 s answering the newest state, holding one target.
  action_chunk_t chunk(int64_t session, int8_t kind) {
    const arm_state_t& st = *states.latest();
    action_chunk_t c;
    c.utime = st.utime;
    c.seq = seq++;
    c.obs_utime = st.utime;
    c.session = session;
    c.source = "test";
    c.dt = 0.1;
    c.horizon = 10;
    c.kind = kind;
    c.num_joints = 0;
    return c;
  }
  /// `ticks` cycles, publishing make_chunk() every 100 ms (from the first).
  template <class MakeChunk>
  void run(int ticks, MakeChunk&& make_chunk) {
    for (int k = 0; k < ticks; ++k) {
      if (k % 100 == 0) {
        action_chunk_t c = make_chunk();
        chunks.publish(&c);
      }
      step();
    }
  }
  /// 2.5 s of chunks holding the tool at `target` with orientation `q0`; the tool position reached.
  Eigen::Vector3d hold_tool_at(const Eigen::Vector3d& target, const Eigen::Quaterniond& q0, int64_t session,
                               double gripper) {
    run(2500, [&] {
      action_chunk_t c = chunk(session, action_chunk_t::KIND_EE_ABSOLUTE);
      for (int i = 0; i < c.horizon; ++i) {
        c.position.push_back({target.x(), target.y(), target.z()});
        c.orientation.push_back({q0.w(), q0.x(), q0.y(), q0.z()});
        c.gripper.push_back(gripper);
      }
      return c;
    });
    return tool_position();
  }
  Eigen::Vector3d tool_position() const {
    const arm_state_t& st = *states.latest();
    return {st.ee_position[0], st.ee_position[1], st.ee_position[2]};
  }
};

}  // namespace

TEST_CASE("node: publishes ARM_STATE every cycle and DRIVER_STATUS at its rate", "[node]") {
  LcmNode lcm("memq://");
  drivers::testing::CanRig rig;
  ManualClock clock(rig.now);
  DriverNode node(lcm, *rig.driver, 10.0, &clock);
  LatestSubscription<arm_state_t> states(lcm, channels::kArmState);
  LatestSubscription<driver_status_t> statuses(lcm, channels::kDriverStatus);
  for (int k = 0; k < 1000; ++k) {
    clock.advance_us(1000);
    node.step(clock.now_us());
  }
  lcm.handle_pending();
  REQUIRE(states.latest() != nullptr);
  CHECK(states.counters().decoded == 1000);
  CHECK(states.latest()->seq == 999);
  CHECK(statuses.counters().decoded == 10);
  CHECK(statuses.latest()->driver == "can");
}

TEST_CASE("node: ESTOP engage stops, release is the recovery command", "[node]") {
  LcmNode lcm("memq://");
  drivers::testing::CanRig rig;
  ManualClock clock(rig.now);
  DriverNode node(lcm, *rig.driver, 10.0, &clock);
  auto run = [&](int n) {
    for (int k = 0; k < n; ++k) {
      clock.advance_us(1000);
      node.step(clock.now_us());
    }
  };
  run(200);
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  publish_estop(lcm, true);
  run(100);
  CHECK(rig.driver->driver_state() == DriverState::kDisabled);
  CHECK((rig.driver->state().fault_flags & arm_state_t::FAULT_ESTOP) != 0);
  publish_estop(lcm, false);
  run(200);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->state().fault_flags == 0);
}

TEST_CASE("e2e: gap-servo + gap-driver-can + emulator track a chunk sequence", "[e2e]") {
  // A pose away from the stretched-out singularity at q = 0.
  const std::vector<double> start = {0.0, 0.5, -0.9, 0.0, -0.6, 0.0};  // tool at (0.59, 0, 0.52)
  drivers::testing::CanRig rig(start);
  ServoOnDriver<drivers::testing::CanRig> loop(rig);
  for (int k = 0; k < 300; ++k) loop.step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  REQUIRE(loop.states.latest() != nullptr);

  // Joint-space chunks (KIND_JOINT): three targets, 2 s each, a fresh chunk every 100 ms.
  const std::vector<std::vector<double>> targets = {{0.2, 0.5, -0.9, 0.0, -0.6, 0.0},
                                                    {0.2, 0.3, -0.6, 0.3, -0.8, 0.2},
                                                    {-0.1, 0.4, -0.7, 0.0, -0.5, -0.2}};
  double worst_final_error = 0.0;
  for (const auto& target : targets) {
    loop.run(2000, [&] {
      action_chunk_t c = loop.chunk(7, action_chunk_t::KIND_JOINT);
      c.num_joints = 6;
      for (int i = 0; i < c.horizon; ++i) {
        c.position.push_back({0.0, 0.0, 0.0});
        c.orientation.push_back({1.0, 0.0, 0.0, 0.0});
        c.gripper.push_back(1.0);
        c.joint_q.push_back(target);
      }
      return c;
    });
    const arm_state_t& st = *loop.states.latest();
    double err = 0.0;
    for (size_t i = 0; i < 6; ++i) err = std::max(err, std::fabs(st.q[i] - target[i]));
    worst_final_error = std::max(worst_final_error, err);
    const auto& ss = loop.servo.status();
    INFO("servo state " << int(ss.state) << " chunks " << ss.chunks_received << " rejected " << ss.chunks_rejected
         << " driver flags " << st.fault_flags);
    CHECK(err < 0.01);
    // The pose in ARM_STATE is the forward kinematics of the measured joints.
    const Kinematics kin(rig.model);
    JointVector q(6);
    for (int i = 0; i < 6; ++i) q[i] = st.q[static_cast<size_t>(i)];
    CHECK((kin.forward(q).translation() - Eigen::Vector3d(st.ee_position[0], st.ee_position[1], st.ee_position[2])).norm() < 1e-9);
  }
  INFO("worst final tracking error " << worst_final_error);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->commands_expired() == 0);
  CHECK(rig.driver->state().command_seq > 0);
  for (int i = 0; i < 6; ++i) {
    const double lo = rig.model.joint(i).limits.lower, hi = rig.model.joint(i).limits.upper;
    CHECK(rig.emu->view(i).max_abs_p_cmd_enabled <= std::max(std::fabs(lo), std::fabs(hi)) + 1e-3);
  }
}

TEST_CASE("e2e: gap-servo + gap-driver-can + emulator track end-effector chunks", "[e2e]") {
  drivers::testing::CanRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0});  // tool at (0.59, 0, 0.52)
  ServoOnDriver<drivers::testing::CanRig> loop(rig);
  for (int k = 0; k < 300; ++k) loop.step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  const Eigen::Vector3d p0 = loop.tool_position();
  const Eigen::Quaterniond q0 = quat_from_wxyz(loop.states.latest()->ee_orientation);
  const std::vector<Eigen::Vector3d> targets = {p0 + Eigen::Vector3d(-0.05, 0.0, 0.0),
                                                p0 + Eigen::Vector3d(-0.05, 0.05, 0.0),
                                                p0 + Eigen::Vector3d(0.0, 0.05, -0.05)};
  for (const auto& target : targets) {  // 2.5 s per target, a fresh chunk every 100 ms
    const Eigen::Vector3d p = loop.hold_tool_at(target, q0, 7, 1.0);
    INFO("target " << target.transpose() << " reached " << p.transpose() << " servo state "
                   << int(loop.servo.status().state));
    CHECK((p - target).norm() < 0.01);
  }
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->commands_expired() == 0);
}

TEST_CASE("e2e: under gravity gap-servo + gap-driver-can track chunks through a stray ESTOP release", "[e2e][gravity]") {
  // The emulated arm has gap6's weight and the driver compensates it; a release over LCM
  // with nothing engaged (a tool "clearing" an ESTOP) must not interrupt the tracking.
  drivers::testing::CanRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0}, false, "AK80-9", true, true);
  ServoOnDriver<drivers::testing::CanRig> loop(rig);
  for (int k = 0; k < 300; ++k) loop.step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  const Eigen::Vector3d p0 = loop.tool_position();
  const Eigen::Quaterniond q0 = quat_from_wxyz(loop.states.latest()->ee_orientation);
  const std::vector<Eigen::Vector3d> targets = {p0 + Eigen::Vector3d(-0.05, 0.0, 0.0),
                                                p0 + Eigen::Vector3d(0.0, 0.05, -0.05)};
  for (const auto& target : targets) {
    const Eigen::Vector3d p = loop.hold_tool_at(target, q0, 11, 1.0);
    INFO("target " << target.transpose() << " reached " << p.transpose());
    CHECK((p - target).norm() < 0.01);
    publish_estop(loop.lcm, false);
  }
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.emu->view(1).enters == 1);  // never re-enabled
  CHECK(std::fabs(rig.emu->view(1).gravity) > 5.0);
}

TEST_CASE("e2e: gap-servo + gap-driver-serial + Dynamixel emulator track end-effector chunks", "[e2e]") {
  drivers::testing::SerialRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0});
  ServoOnDriver<drivers::testing::SerialRig> loop(rig);
  for (int k = 0; k < 300; ++k) loop.step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  const Eigen::Vector3d p0 = loop.tool_position();
  const Eigen::Quaterniond q0 = quat_from_wxyz(loop.states.latest()->ee_orientation);
  const std::vector<Eigen::Vector3d> targets = {p0 + Eigen::Vector3d(-0.05, 0.0, 0.0),
                                                p0 + Eigen::Vector3d(-0.05, 0.05, -0.03)};
  for (const auto& target : targets) {
    const Eigen::Vector3d p = loop.hold_tool_at(target, q0, 9, 0.3);
    INFO("target " << target.transpose() << " reached " << p.transpose());
    CHECK((p - target).norm() < 0.01);
  }
  CHECK(rig.driver->state().gripper == Approx(0.3).margin(0.05));
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
}
