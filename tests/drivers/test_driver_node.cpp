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
  LcmNode lcm("memq://");
  // A pose away from the stretched-out singularity at q = 0.
  const std::vector<double> start = {0.0, 0.5, -0.9, 0.0, -0.6, 0.0};  // tool at (0.59, 0, 0.52)
  drivers::testing::CanRig rig(start);
  ManualClock clock(rig.now);
  DriverNode driver_node(lcm, *rig.driver, 10.0, &clock);
  controller::ServoConfig sc;
  sc.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  controller::ServoNode servo(lcm, rig.model, sc);
  LatestSubscription<arm_state_t> states(lcm, channels::kArmState);
  Publisher<action_chunk_t> chunks(lcm, channels::kPolicyAction);

  auto step = [&]() {
    clock.advance_us(1000);
    driver_node.step(clock.now_us());  // ARM_COMMAND of the last state in, cycle, ARM_STATE out
    lcm.handle_pending();              // the servo answers ARM_STATE
    servo.poll(monotonic_us());
  };
  for (int k = 0; k < 300; ++k) step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  REQUIRE(states.latest() != nullptr);

  // Joint-space chunks (KIND_JOINT): three targets, 2 s each, a fresh chunk every 100 ms.
  const std::vector<std::vector<double>> targets = {{0.2, 0.5, -0.9, 0.0, -0.6, 0.0},
                                                    {0.2, 0.3, -0.6, 0.3, -0.8, 0.2},
                                                    {-0.1, 0.4, -0.7, 0.0, -0.5, -0.2}};
  int64_t seq = 0;
  double worst_final_error = 0.0;
  for (const auto& target : targets) {
    for (int k = 0; k < 2000; ++k) {
      if (k % 100 == 0) {
        const arm_state_t& st = *states.latest();
        action_chunk_t c;
        c.utime = st.utime;
        c.seq = seq++;
        c.obs_utime = st.utime;
        c.session = 7;
        c.source = "test";
        c.dt = 0.1;
        c.horizon = 10;
        c.kind = action_chunk_t::KIND_JOINT;
        c.num_joints = 6;
        for (int i = 0; i < c.horizon; ++i) {
          c.position.push_back({0.0, 0.0, 0.0});
          c.orientation.push_back({1.0, 0.0, 0.0, 0.0});
          c.gripper.push_back(1.0);
          c.joint_q.push_back(target);
        }
        chunks.publish(&c);
      }
      step();
    }
    const arm_state_t& st = *states.latest();
    double err = 0.0;
    for (size_t i = 0; i < 6; ++i) err = std::max(err, std::fabs(st.q[i] - target[i]));
    worst_final_error = std::max(worst_final_error, err);
    const auto& ss = servo.status();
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
  LcmNode lcm("memq://");
  drivers::testing::CanRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0});  // tool at (0.59, 0, 0.52)
  ManualClock clock(rig.now);
  DriverNode driver_node(lcm, *rig.driver, 10.0, &clock);
  controller::ServoConfig sc;
  sc.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  controller::ServoNode servo(lcm, rig.model, sc);
  LatestSubscription<arm_state_t> states(lcm, channels::kArmState);
  Publisher<action_chunk_t> chunks(lcm, channels::kPolicyAction);
  auto step = [&]() {
    clock.advance_us(1000);
    driver_node.step(clock.now_us());
    lcm.handle_pending();
    servo.poll(monotonic_us());
  };
  for (int k = 0; k < 300; ++k) step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  const arm_state_t s0 = *states.latest();
  const Eigen::Vector3d p0(s0.ee_position[0], s0.ee_position[1], s0.ee_position[2]);
  const Eigen::Quaterniond q0 = quat_from_wxyz(s0.ee_orientation);
  const std::vector<Eigen::Vector3d> targets = {p0 + Eigen::Vector3d(-0.05, 0.0, 0.0),
                                                p0 + Eigen::Vector3d(-0.05, 0.05, 0.0),
                                                p0 + Eigen::Vector3d(0.0, 0.05, -0.05)};
  int64_t seq = 0;
  for (const auto& target : targets) {
    for (int k = 0; k < 2500; ++k) {  // 2.5 s per target, a fresh chunk every 100 ms
      if (k % 100 == 0) {
        const arm_state_t& st = *states.latest();
        action_chunk_t c;
        c.utime = st.utime;
        c.seq = seq++;
        c.obs_utime = st.utime;
        c.session = 7;
        c.source = "test";
        c.dt = 0.1;
        c.horizon = 10;
        c.kind = action_chunk_t::KIND_EE_ABSOLUTE;
        for (int i = 0; i < c.horizon; ++i) {
          c.position.push_back({target.x(), target.y(), target.z()});
          c.orientation.push_back({q0.w(), q0.x(), q0.y(), q0.z()});
          c.gripper.push_back(1.0);
        }
        c.num_joints = 0;
        chunks.publish(&c);
      }
      step();
    }
    const arm_state_t& st = *states.latest();
    const Eigen::Vector3d p(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
    INFO("target " << target.transpose() << " reached " << p.transpose() << " servo state "
                   << int(servo.status().state));
    CHECK((p - target).norm() < 0.01);
  }
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->commands_expired() == 0);
}

TEST_CASE("e2e: gap-servo + gap-driver-serial + Dynamixel emulator track end-effector chunks", "[e2e]") {
  LcmNode lcm("memq://");
  drivers::testing::SerialRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0});
  ManualClock clock(rig.now);
  DriverNode driver_node(lcm, *rig.driver, 10.0, &clock);
  controller::ServoConfig sc;
  sc.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  controller::ServoNode servo(lcm, rig.model, sc);
  LatestSubscription<arm_state_t> states(lcm, channels::kArmState);
  Publisher<action_chunk_t> chunks(lcm, channels::kPolicyAction);
  auto step = [&]() {
    clock.advance_us(1000);
    driver_node.step(clock.now_us());
    lcm.handle_pending();
    servo.poll(monotonic_us());
  };
  for (int k = 0; k < 300; ++k) step();
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  const arm_state_t s0 = *states.latest();
  const Eigen::Vector3d p0(s0.ee_position[0], s0.ee_position[1], s0.ee_position[2]);
  const Eigen::Quaterniond q0 = quat_from_wxyz(s0.ee_orientation);
  const std::vector<Eigen::Vector3d> targets = {p0 + Eigen::Vector3d(-0.05, 0.0, 0.0),
                                                p0 + Eigen::Vector3d(-0.05, 0.05, -0.03)};
  int64_t seq = 0;
  for (const auto& target : targets) {
    for (int k = 0; k < 2500; ++k) {
      if (k % 100 == 0) {
        const arm_state_t& st = *states.latest();
        action_chunk_t c;
        c.utime = st.utime;
        c.seq = seq++;
        c.obs_utime = st.utime;
        c.session = 9;
        c.source = "test";
        c.dt = 0.1;
        c.horizon = 10;
        c.kind = action_chunk_t::KIND_EE_ABSOLUTE;
        for (int i = 0; i < c.horizon; ++i) {
          c.position.push_back({target.x(), target.y(), target.z()});
          c.orientation.push_back({q0.w(), q0.x(), q0.y(), q0.z()});
          c.gripper.push_back(0.3);
        }
        c.num_joints = 0;
        chunks.publish(&c);
      }
      step();
    }
    const arm_state_t& st = *states.latest();
    const Eigen::Vector3d p(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
    INFO("target " << target.transpose() << " reached " << p.transpose());
    CHECK((p - target).norm() < 0.01);
  }
  CHECK(rig.driver->state().gripper == Approx(0.3).margin(0.05));
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
}
