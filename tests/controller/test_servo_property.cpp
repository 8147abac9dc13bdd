// Property tests over hundreds of random seeds: random and hostile chunk streams (teleports,
// NaN, garbage sizes, wrong kinds, stale and future stamps, joint-space jumps, e-stops)
// never produce a command beyond the position, velocity, acceleration or jerk limits, and
// never a discontinuity at a seam.
#include <catch2/catch.hpp>

#include <algorithm>
#include <random>

#include "gap/controller/servo_core.hpp"
#include "servo_test_util.hpp"

using gap::controller::ServoCore;

namespace {

struct Stream {
  explicit Stream(uint32_t seed) : rng(seed) {}
  double u(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }
  int i(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); }

  /// One chunk from the zoo. `now` is the servo's newest state time.
  gap::action_chunk_t make(int64_t now, const Eigen::Vector3d& tool) {
    const int kind = i(0, 11);
    const int horizon = i(1, 12);
    Eigen::Vector3d p = tool + Eigen::Vector3d(u(-0.1, 0.1), u(-0.1, 0.1), u(-0.1, 0.1));
    if (kind == 1) p = Eigen::Vector3d(u(-3, 3), u(-3, 3), u(-3, 3));  // teleport, outside the box
    Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()));
    if (kind == 2) q = Eigen::Quaterniond::UnitRandom();  // any orientation, also flipped
    q = Eigen::Quaterniond(Eigen::AngleAxisd(u(-0.3, 0.3), Eigen::Vector3d::UnitZ())) * q;
    int64_t obs = now - static_cast<int64_t>(u(0, 150000));
    if (kind == 3) obs = now - static_cast<int64_t>(u(300000, 2000000));  // stale
    if (kind == 4) obs = now + static_cast<int64_t>(u(0, 100000));        // future
    auto c = gap::controller::testing::ee_chunk(obs, ++seq, p, q, u(-0.5, 1.5), horizon, kind == 5 ? u(0.001, 0.3) : 0.1,
                                kind == 6 ? i(1, 3) : 1);
    // Waypoints that wander within the chunk (a moving target).
    for (int k = 0; k < horizon; ++k) {
      auto& row = c.position[static_cast<size_t>(k)];
      for (int d = 0; d < 3; ++d) row[static_cast<size_t>(d)] += 0.01 * k * u(-1, 1);
    }
    if (kind == 7) c.position[static_cast<size_t>(i(0, horizon - 1))][static_cast<size_t>(i(0, 2))] = NAN;
    if (kind == 8) c.horizon = horizon + i(1, 3);  // lies about its size
    if (kind == 9 || kind == 10) {                 // joint space, sometimes far out of range
      c.kind = gap::action_chunk_t::KIND_JOINT;
      c.num_joints = 6;
      c.joint_q.assign(static_cast<size_t>(horizon), std::vector<double>(6, 0.0));
      for (auto& row : c.joint_q)
        for (auto& v : row) v = kind == 10 ? u(-6, 6) : u(-1.5, 1.5);
    }
    if (kind == 11) c.orientation[0] = {u(-1e-3, 1e-3), 0.0, 0.0, 0.0};  // degenerate quaternion
    return c;
  }
  std::mt19937 rng;
  int64_t seq = 0;
};

}  // namespace

TEST_CASE("property: hostile chunk streams never break a limit or jump at a seam", "[servo][property]") {
  const auto& model = gap::controller::testing::gap6();
  auto cfg = gap::controller::testing::default_config();
  cfg.estop_mode = "brake";  // "hold" stops at once by design; brake is the limit-respecting one
  double worst_v = 0, worst_a = 0, worst_j = 0, worst_jump = 0, worst_soft = -1;
  double worst_lin_v = 0, worst_ang_v = 0, worst_lin_a = 0, worst_ang_a = 0, worst_lin_j = 0, worst_ang_j = 0;
  double braking_a = 0, braking_j = 0;
  int64_t status_cartesian = 0, status_brakes = 0;  // the same while a joint brakes for a position limit
  uint64_t guard_steps = 0, guard_interventions = 0, guard_recoveries = 0, guard_conflicts = 0;
  uint64_t accepted = 0, rejected = 0, clamped = 0;
  const uint32_t seeds = 300;
  for (uint32_t seed = 1; seed <= seeds; ++seed) {
    Stream s(seed);
    ServoCore core(model, cfg);
    gap::arm_command_t cmd;
    core.prepare(&cmd);
    std::vector<double> q0(6);
    for (int i = 0; i < 6; ++i) q0[static_cast<size_t>(i)] = s.u(-0.6, 0.6);
    gap::controller::testing::FakeArm arm(model, q0);
    arm.state.utime = 1000000;
    gap::controller::testing::LimitChecker check(model);
    gap::controller::testing::CartesianChecker cart(model);
    int since_brake = 1000;
    core.tick(arm.state, &cmd);
    for (int k = 0; k < 2500; ++k) {
      // Chunks at ~10 Hz with jitter, sometimes bursts; rare e-stops with release.
      if (k % 100 == static_cast<int>(seed % 100) || s.i(0, 400) == 0) {
        const Eigen::Vector3d tool(arm.state.ee_position[0], arm.state.ee_position[1], arm.state.ee_position[2]);
        core.on_chunk(s.make(arm.state.utime, tool));
      }
      if (s.i(0, 3000) == 0) {
        gap::estop_t e;
        e.engage = true;
        core.on_estop(e);
      }
      if (s.i(0, 300) == 0) {
        gap::estop_t e;
        e.engage = false;
        core.on_estop(e);
      }
      arm.next(cmd);
      core.tick(arm.state, &cmd);
      REQUIRE(cmd.mode == gap::arm_command_t::MODE_POSITION + 0);
      check.add(cmd, 1e-3);
      since_brake = (core.limit_flags() & gap::controller::kLimitPosition) ? 0 : since_brake + 1;
      cart.add(cmd, 1e-3, since_brake < 3);
    }
    INFO("seed " << seed);
    REQUIRE(check.nonfinite == 0);
    REQUIRE(check.hard_violations == 0);
    REQUIRE(check.soft_excess <= 1e-6);
    REQUIRE(check.worst_v <= 1.0 + 1e-9);
    REQUIRE(check.worst_a <= 1.0 + 1e-9);
    REQUIRE(check.worst_j <= 1.0 + 1e-9);
    REQUIRE(check.worst_pos_jump <= 5e-8);
    REQUIRE(core.counters().guard_interventions == 0);
    // The commanded tool: J(q) dq within the Cartesian speed limits at every tick.
    REQUIRE(cart.lin_v <= 1.0 + 1e-9);
    REQUIRE(cart.ang_v <= 1.0 + 1e-9);
    // Its rate and the rate of that within the tool's acceleration and jerk limits, except
    // while a joint brakes for a position limit (recorded apart below).
    REQUIRE(cart.lin_a <= 1.0 + 1e-6);
    REQUIRE(cart.ang_a <= 1.0 + 1e-6);
    REQUIRE(cart.lin_j <= 1.0 + 1e-6);
    REQUIRE(cart.ang_j <= 1.0 + 1e-6);
    worst_lin_v = std::max(worst_lin_v, cart.lin_v);
    worst_ang_v = std::max(worst_ang_v, cart.ang_v);
    worst_lin_a = std::max(worst_lin_a, cart.lin_a);
    worst_ang_a = std::max(worst_ang_a, cart.ang_a);
    worst_lin_j = std::max(worst_lin_j, cart.lin_j);
    worst_ang_j = std::max(worst_ang_j, cart.ang_j);
    braking_a = std::max({braking_a, cart.lin_a_braking, cart.ang_a_braking});
    braking_j = std::max({braking_j, cart.lin_j_braking, cart.ang_j_braking});
    // SERVO_STATUS reports what shaped the commands.
    gap::servo_status_t status{};
    core.fill_status(&status);
    REQUIRE(status.cartesian_limited == static_cast<int64_t>(core.counters().cartesian_limited));
    REQUIRE(status.position_brakes == static_cast<int64_t>(core.counters().position_brakes));
    REQUIRE(status.cartesian_limited <= status.commands_clamped);
    REQUIRE(status.position_brakes <= status.commands_clamped);
    status_cartesian += status.cartesian_limited;
    status_brakes += status.position_brakes;
    const auto& g = core.cartesian_guard().counters();
    guard_steps += g.steps;
    guard_interventions += g.interventions;
    guard_recoveries += g.recoveries;
    guard_conflicts += g.conflicts;
    worst_v = std::max(worst_v, check.worst_v);
    worst_a = std::max(worst_a, check.worst_a);
    worst_j = std::max(worst_j, check.worst_j);
    worst_jump = std::max(worst_jump, check.worst_pos_jump);
    worst_soft = std::max(worst_soft, check.soft_excess);
    accepted += core.chunks().counters().accepted;
    rejected += core.chunks().counters().rejected;
    clamped += core.chunks().counters().targets_clamped;
  }
  // Worst ratios to the limits over all seeds (1.0 = at the limit), for the record.
  std::printf("property: %u seeds, chunks accepted %llu rejected %llu targets clamped %llu; worst "
              "v %.4f a %.4f j %.4f, position-velocity mismatch %.2e rad, soft-limit excess %.2e rad, "
              "tool speed linear %.4f angular %.4f, tool acceleration linear %.4f angular %.4f, tool "
              "jerk linear %.4f angular %.4f of the Cartesian limits (while a joint brakes for a position "
              "limit: acceleration %.3f, jerk %.3f); guard: %llu of %llu steps replaced, %llu recoveries, %llu conflicts\n",
              seeds, static_cast<unsigned long long>(accepted), static_cast<unsigned long long>(rejected),
              static_cast<unsigned long long>(clamped), worst_v, worst_a, worst_j, worst_jump, worst_soft,
              worst_lin_v, worst_ang_v, worst_lin_a, worst_ang_a, worst_lin_j, worst_ang_j, braking_a, braking_j,
              static_cast<unsigned long long>(guard_interventions), static_cast<unsigned long long>(guard_steps),
              static_cast<unsigned long long>(guard_recoveries), static_cast<unsigned long long>(guard_conflicts));
  CHECK(accepted > 0);
  CHECK(rejected > 0);
  // Position limits come first: a joint braking for one can take the tool beyond its
  // acceleration or jerk limit. The guard slows the whole arm along its velocity as soon as a
  // joint heads for a limit fast, so the brake is gentle: measured 0.95 of the acceleration
  // limit here (gap-bench servo's harsher teleports: up to 1.23). This bounds it.
  CHECK(status_cartesian > 0);
  CHECK(status_brakes > 0);
  CHECK(braking_a <= 1.25);
  CHECK(braking_j <= 1.25);
  CHECK(guard_conflicts <= 5);
}
