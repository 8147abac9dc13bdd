// ServoCore: the tick without I/O, driven with synthetic sim-time ARM_STATE messages.
#include <catch2/catch.hpp>

#include "gap/controller/servo_core.hpp"
#include "servo_test_util.hpp"

using gap::controller::ChunkResult;
using gap::controller::ServoCore;
using gap::controller::testing::FakeArm;
using gap::controller::testing::LimitChecker;
// Local copies: LCM's static const members have no out-of-line definition (Catch binds by reference).
constexpr int8_t kWaiting = gap::servo_status_t::STATE_WAITING;
constexpr int8_t kHolding = gap::servo_status_t::STATE_HOLDING;
constexpr int8_t kTracking = gap::servo_status_t::STATE_TRACKING;
constexpr int8_t kDecelerating = gap::servo_status_t::STATE_DECELERATING;
constexpr int8_t kEstop = gap::servo_status_t::STATE_ESTOP;
constexpr int8_t kFault = gap::servo_status_t::STATE_FAULT;
constexpr int8_t kModePosition = gap::arm_command_t::MODE_POSITION;
constexpr int8_t kModeDamping = gap::arm_command_t::MODE_DAMPING;

namespace {

struct Rig {
  explicit Rig(gap::controller::ServoConfig cfg = gap::controller::testing::default_config())
      : model(gap::controller::testing::gap6()), core(model, cfg), arm(model), check(model) {
    core.prepare(&cmd);
    arm.state.utime = 1000000;
    core.tick(arm.state, &cmd);  // first state: initialise
  }
  /// Run `ticks` ticks of 1 ms; every command goes through the limit checker.
  void run(int ticks) {
    for (int i = 0; i < ticks; ++i) {
      arm.next(cmd);
      core.tick(arm.state, &cmd);
      if (cmd.mode == kModePosition) check.add(cmd, 1e-3);
    }
  }
  Eigen::Vector3d tool() const {
    return Eigen::Vector3d(arm.state.ee_position[0], arm.state.ee_position[1], arm.state.ee_position[2]);
  }
  const gap::RobotModel& model;
  ServoCore core;
  FakeArm arm;
  LimitChecker check;
  gap::arm_command_t cmd{};
};

/// One chunk followed to its end: these tests send no second one (the source timeout has its own tests).
gap::controller::ServoConfig single_chunk_config() {
  auto cfg = gap::controller::testing::default_config();
  cfg.source_timeout_ms = 0.0;
  return cfg;
}

const Eigen::Quaterniond kDown = Eigen::Quaterniond(gap::controller::testing::fk(gap::controller::testing::gap6(), {0, 0, 0, 0, 0, 0}).linear());

}  // namespace

TEST_CASE("first state initialises to a hold at the measured position", "[servo]") {
  Rig r;
  CHECK(r.core.state() == kHolding);
  CHECK(r.cmd.state_seq == r.arm.state.seq);
  CHECK(r.cmd.utime == r.arm.state.utime);
  CHECK(r.cmd.mode == kModePosition);
  for (int i = 0; i < 6; ++i) CHECK(r.cmd.q[static_cast<size_t>(i)] == 0.0);
}

TEST_CASE("tracks an end-effector chunk to a reachable target", "[servo]") {
  Rig r(single_chunk_config());
  const Eigen::Vector3d target(0.35, 0.05, 0.30);
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, target, kDown, 0.2);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(5);
  CHECK(r.core.state() == kTracking);
  r.run(800);
  INFO("tool " << r.tool().transpose());
  CHECK((r.tool() - target).norm() < 1e-3);
  CHECK(r.core.gripper_command() == Approx(0.2).margin(1e-6));
  // After the chunk's last step (0.9 s) it expires, decelerates and holds.
  r.run(300);
  CHECK(r.core.state() == kHolding);
  CHECK(r.core.counters().expiries == 1);
  CHECK(r.check.hard_violations == 0);
  CHECK(r.check.worst_v <= 1.0 + 1e-9);
  CHECK(r.check.worst_a <= 1.0 + 1e-9);
  CHECK(r.check.worst_j <= 1.0 + 1e-9);
  CHECK(r.core.counters().guard_interventions == 0);
}

TEST_CASE("expiry decelerates within limits to a hold and only a fresh chunk resumes", "[servo][watchdog]") {
  Rig r;
  // A far target with a short chunk: it runs out while the arm is still moving fast.
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.45, 0.2, 0.25), kDown, 1.0, 2);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(150);
  CHECK(r.core.state() == kTracking);
  r.run(60);  // the chunk covered 200 ms
  CHECK(r.core.state() == kDecelerating);
  CHECK(r.core.counters().expiries == 1);
  // A chunk computed before the expiry (here: 60 ms ago) does not restart the motion.
  auto late = gap::controller::testing::ee_chunk(r.arm.state.utime - 60000, 2, Eigen::Vector3d(0.45, 0.2, 0.25), kDown);
  CHECK(r.core.on_chunk(late) == ChunkResult::kStartGuard);
  r.run(500);
  CHECK(r.core.state() == kHolding);
  CHECK(r.core.trajectory().at_rest());
  const auto held = r.cmd.q;
  r.run(200);
  CHECK(r.cmd.q == held);
  r.run(10);
  CHECK(r.core.state() == kHolding);
  // A fresh chunk resumes.
  auto fresh = gap::controller::testing::ee_chunk(r.arm.state.utime, 3, Eigen::Vector3d(0.35, 0.0, 0.30), kDown);
  CHECK(r.core.on_chunk(fresh) == ChunkResult::kAccepted);
  r.run(2);
  CHECK(r.core.state() == kTracking);
  CHECK(r.check.hard_violations == 0);
  CHECK(r.check.worst_v <= 1.0 + 1e-9);
  CHECK(r.check.worst_a <= 1.0 + 1e-9);
  CHECK(r.check.worst_j <= 1.0 + 1e-9);
}

TEST_CASE("a chunk source that goes silent stops the arm before its last chunk ends", "[servo][watchdog]") {
  // The expert's chunks reach 0.9 s ahead: after 300 ms without a new one the servo gives up
  // on the rest of the last chunk and decelerates, instead of moving for most of a second more.
  Rig r;
  const Eigen::Vector3d far(0.45, 0.2, 0.25);
  REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 1, far, kDown)) == ChunkResult::kAccepted);
  r.run(295);
  CHECK(r.core.state() == kTracking);
  r.run(10);
  CHECK(r.core.state() == kDecelerating);
  CHECK(r.core.counters().source_timeouts == 1);
  CHECK(r.core.counters().expiries == 1);
  r.run(400);
  CHECK(r.core.state() == kHolding);
  const auto held = r.cmd.q;
  r.run(500);
  CHECK(r.cmd.q == held);
  CHECK(r.check.hard_violations == 0);
  CHECK(r.check.worst_v <= 1.0 + 1e-9);
  CHECK(r.check.worst_a <= 1.0 + 1e-9);
  CHECK(r.check.worst_j <= 1.0 + 1e-9);
}

TEST_CASE("a chunk source at 10 Hz never trips the source timeout and 0 disables it", "[servo][watchdog]") {
  const Eigen::Vector3d far(0.45, 0.2, 0.25);
  SECTION("fresh chunks every 100 ms keep tracking") {
    Rig r;
    for (int k = 0; k < 20; ++k) {
      REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, k + 1, far, kDown)) == ChunkResult::kAccepted);
      r.run(100);
      CHECK(r.core.state() == kTracking);
    }
    CHECK(r.core.counters().source_timeouts == 0);
    CHECK(r.core.counters().expiries == 0);
  }
  SECTION("a late chunk (250 ms) does not stop the arm") {
    Rig r;
    REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 1, far, kDown)) == ChunkResult::kAccepted);
    r.run(250);
    REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 2, far, kDown)) == ChunkResult::kAccepted);
    r.run(250);
    CHECK(r.core.state() == kTracking);
    CHECK(r.core.counters().source_timeouts == 0);
  }
  SECTION("source_timeout_ms = 0 follows the last chunk to its end") {
    auto cfg = gap::controller::testing::default_config();
    cfg.source_timeout_ms = 0.0;
    Rig r(cfg);
    REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 1, far, kDown)) == ChunkResult::kAccepted);
    r.run(850);
    CHECK(r.core.state() == kTracking);
    r.run(100);
    CHECK(r.core.state() != kTracking);
    CHECK(r.core.counters().source_timeouts == 0);
  }
}

TEST_CASE("with a wall clock the source is gone only when silent on both clocks", "[servo][watchdog]") {
  // A lockstep sim at 5x real time: 300 ms of ARM_STATE time is 60 ms of wall time, and a
  // teleop or policy process 60 ms late is not gone. A dead one is silent on both.
  const Eigen::Vector3d far(0.45, 0.2, 0.25);
  auto run_with_wall = [](Rig& r, int ticks, int64_t* wall_us, int64_t wall_per_tick_us) {
    for (int i = 0; i < ticks; ++i) {
      r.arm.next(r.cmd);
      *wall_us += wall_per_tick_us;
      r.core.tick(r.arm.state, &r.cmd, *wall_us);
      if (r.cmd.mode == kModePosition) r.check.add(r.cmd, 1e-3);
    }
  };
  SECTION("sim 2.5x faster than the wall clock: silent 400 ms of sim time is 160 ms of wall time") {
    Rig r;
    int64_t wall = 5'000'000;
    REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 1, far, kDown), wall) == ChunkResult::kAccepted);
    run_with_wall(r, 400, &wall, 400);
    CHECK(r.core.state() == kTracking);
    CHECK(r.core.counters().source_timeouts == 0);
    run_with_wall(r, 400, &wall, 400);  // 320 ms of wall time, 800 ms of the chunk's 900: gone
    CHECK(r.core.state() != kTracking);
    CHECK(r.core.counters().source_timeouts == 1);
  }
  SECTION("real time: the timeout fires after 300 ms as without a wall clock") {
    Rig r;
    int64_t wall = 5'000'000;
    REQUIRE(r.core.on_chunk(gap::controller::testing::ee_chunk(r.arm.state.utime, 1, far, kDown), wall) == ChunkResult::kAccepted);
    run_with_wall(r, 295, &wall, 1000);
    CHECK(r.core.state() == kTracking);
    run_with_wall(r, 10, &wall, 1000);
    CHECK(r.core.state() == kDecelerating);
    CHECK(r.core.counters().source_timeouts == 1);
  }
}

TEST_CASE("start guard: chunks computed before the servo started are ignored", "[servo][watchdog]") {
  Rig r;
  auto old = gap::controller::testing::ee_chunk(r.arm.state.utime - 1000, 1, Eigen::Vector3d(0.35, 0.0, 0.30), kDown);
  CHECK(r.core.on_chunk(old) == ChunkResult::kStartGuard);
  r.run(5);
  CHECK(r.core.state() == kHolding);
}

TEST_CASE("e-stop holds at once and never resumes on its own", "[servo][estop]") {
  Rig r;
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.45, 0.1, 0.25), kDown);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(200);
  gap::estop_t e;
  e.engage = true;
  r.core.on_estop(e);
  CHECK(r.core.state() == kEstop);
  r.run(1);
  const auto held = r.cmd.q;
  for (double v : r.cmd.dq) CHECK(v == 0.0);
  r.run(500);
  CHECK(r.cmd.q == held);
  CHECK(r.core.state() == kEstop);
  CHECK((r.core.fault_flags() & gap::arm_state_t::FAULT_ESTOP) != 0);
  // Chunks are refused while engaged, even fresh ones.
  auto fresh = gap::controller::testing::ee_chunk(r.arm.state.utime, 2, Eigen::Vector3d(0.35, 0.0, 0.30), kDown);
  r.core.on_chunk(fresh);
  r.run(50);
  CHECK(r.cmd.q == held);
  e.engage = false;
  r.core.on_estop(e);
  r.run(50);
  CHECK(r.core.state() == kHolding);  // released, but holding until a fresh chunk
  CHECK(r.cmd.q == held);
  fresh.seq = 3;
  fresh.obs_utime = r.arm.state.utime;
  REQUIRE(r.core.on_chunk(fresh) == ChunkResult::kAccepted);
  r.run(5);
  CHECK(r.core.state() == kTracking);
}

TEST_CASE("e-stop in damping mode commands MODE_DAMPING and re-syncs on release", "[servo][estop]") {
  auto cfg = gap::controller::testing::default_config();
  cfg.estop_mode = "damping";
  Rig r(cfg);
  gap::estop_t e;
  e.engage = true;
  r.core.on_estop(e);
  r.run(3);
  CHECK(r.cmd.mode == kModeDamping);
  CHECK(r.cmd.kd[0] > 0.0);
  e.engage = false;
  r.core.on_estop(e);
  r.run(3);
  CHECK(r.cmd.mode == kModePosition);
  CHECK(r.core.state() == kHolding);
}

TEST_CASE("e-stop in brake mode decelerates within the limits", "[servo][estop]") {
  auto cfg = gap::controller::testing::default_config();
  cfg.estop_mode = "brake";
  Rig r(cfg);
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.45, 0.2, 0.25), kDown);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(200);
  gap::estop_t e;
  e.engage = true;
  r.core.on_estop(e);
  r.run(600);
  CHECK(r.core.trajectory().at_rest());
  CHECK(r.check.worst_a <= 1.0 + 1e-9);
  CHECK(r.check.worst_j <= 1.0 + 1e-9);
}

TEST_CASE("a hardware e-stop flag in ARM_STATE engages the servo's e-stop", "[servo][estop]") {
  Rig r;
  r.arm.state.fault_flags = gap::arm_state_t::FAULT_ESTOP;
  r.run(2);
  CHECK(r.core.state() == kEstop);
  r.arm.state.fault_flags = 0;
  r.run(20);
  CHECK(r.core.state() == kEstop);  // still needs the explicit release
}

TEST_CASE("NaN, garbage and mismatched ARM_STATE never reach the command", "[servo][hostile]") {
  Rig r;
  r.run(10);
  const auto good_q = r.cmd.q;
  gap::arm_state_t bad = r.arm.state;
  bad.utime += 1000;
  bad.q[2] = NAN;
  r.core.tick(bad, &r.cmd);
  CHECK(r.cmd.q == good_q);
  CHECK(r.core.counters().states_rejected == 1);
  bad.q[2] = 0.0;
  bad.dq[0] = INFINITY;
  r.core.tick(bad, &r.cmd);
  CHECK(r.cmd.q == good_q);
  // Wrong joint count: a fault, answered with the last command, not a crash.
  bad = r.arm.state;
  bad.num_joints = 7;
  bad.q.assign(7, 0.0);
  bad.dq.assign(7, 0.0);
  r.core.tick(bad, &r.cmd);
  CHECK(r.core.state() == kFault);
  CHECK((r.core.fault_flags() & gap::servo_status_t::FAULT_JOINT_MISMATCH) != 0);
  CHECK(r.cmd.num_joints == 6);
  for (double v : r.cmd.q) CHECK(std::isfinite(v));
  // Size fields that lie about the arrays.
  bad = r.arm.state;
  bad.q.resize(3);
  r.core.tick(bad, &r.cmd);
  CHECK(r.core.state() == kFault);
  // A valid state again: re-synced and holding.
  r.run(2);
  CHECK(r.core.state() == kHolding);
  CHECK((r.core.fault_flags() & gap::servo_status_t::FAULT_JOINT_MISMATCH) == 0);
  // Stale and repeated stamps are answered without stepping.
  const auto q_before = r.cmd.q;
  gap::arm_state_t rep = r.arm.state;
  r.core.tick(rep, &r.cmd);
  r.core.tick(rep, &r.cmd);
  CHECK(r.core.counters().states_stale == 2);
  CHECK(r.cmd.q == q_before);
  // NaN in the measured tool pose: tracking error falls back to FK, stays finite.
  r.arm.state.ee_position[0] = NAN;
  r.core.tick(r.arm.state, &r.cmd);
  CHECK(std::isfinite(r.core.tracking_error_m()));
}

TEST_CASE("watchdog timeout faults and re-syncs from the measured joints", "[servo][watchdog]") {
  Rig r;
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.45, 0.1, 0.25), kDown);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(100);
  r.core.on_state_timeout();
  CHECK(r.core.state() == kFault);
  CHECK((r.core.fault_flags() & gap::servo_status_t::FAULT_STATE_TIMEOUT) != 0);
  // The arm moved meanwhile (e.g. it sagged): the servo starts again from where it is.
  r.arm.state.q[1] += 0.05;
  r.arm.state.dq.assign(6, 0.0);
  r.arm.state.utime += 200000;
  r.core.tick(r.arm.state, &r.cmd);
  CHECK(r.core.state() == kHolding);
  CHECK(r.cmd.q[1] == r.arm.state.q[1]);
  CHECK(r.core.counters().state_timeouts == 1);
}

TEST_CASE("a large utime gap re-syncs instead of integrating over it", "[servo][watchdog]") {
  Rig r;
  r.run(10);
  r.arm.state.utime += 500000;
  r.core.tick(r.arm.state, &r.cmd);
  CHECK(r.core.counters().state_gaps == 1);
  CHECK(r.core.state() == kHolding);
}

TEST_CASE("joint-space chunks bypass IK", "[servo]") {
  Rig r(single_chunk_config());
  gap::action_chunk_t c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d::Zero(), kDown);
  c.kind = gap::action_chunk_t::KIND_JOINT;
  c.position.clear();
  c.orientation.clear();
  c.num_joints = 6;
  c.joint_q.assign(9, std::vector<double>{0.3, -0.2, 0.4, 0.1, 0.5, -0.3});
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  r.run(880);
  for (int i = 0; i < 6; ++i) CHECK(r.cmd.q[static_cast<size_t>(i)] == Approx(c.joint_q[0][static_cast<size_t>(i)]).margin(1e-4));
  CHECK(r.check.worst_j <= 1.0 + 1e-9);
}

TEST_CASE("impedance mode carries kp and kd from the configuration", "[servo]") {
  auto cfg = gap::controller::testing::default_config();
  cfg.command_mode = "impedance";
  cfg.impedance_kp = {50.0, 60.0};
  cfg.impedance_kd = {3.0};
  Rig r(cfg);
  r.run(1);
  CHECK(r.cmd.mode == gap::arm_command_t::MODE_IMPEDANCE + 0);
  CHECK(r.cmd.kp[0] == 50.0);
  CHECK(r.cmd.kp[5] == 60.0);  // the last value repeats
  CHECK(r.cmd.kd[3] == 3.0);
}

TEST_CASE("gripper follows with its own rate limit", "[servo]") {
  Rig r(single_chunk_config());
  auto c = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.30, 0.0, 0.35), kDown, 0.0);
  REQUIRE(r.core.on_chunk(c) == ChunkResult::kAccepted);
  double prev = 1.0, worst = 0.0;
  for (int k = 0; k < 800; ++k) {
    r.run(1);
    worst = std::max(worst, std::fabs(r.cmd.gripper - prev) / 1e-3);
    prev = r.cmd.gripper;
  }
  CHECK(r.cmd.gripper == Approx(0.0).margin(1e-9));
  CHECK(worst <= r.model.gripper().max_rate * (1.0 + 1e-9));
}
