// CartesianGuard on the bare joint trajectory (no IK, no chunks): random joint velocity
// targets whose tool twist is within the Cartesian limits, from random states. Without the
// guard, per-joint jerk-limited tracking makes the tool run faster than the limit on the way
// (joints with different limits arrive at different times); with it, never, and the tool's
// acceleration and jerk stay within theirs (tool jerk limits tighter than gap6's own, which
// its joints cannot reach). Also: the guard
// leaves a step that is far from the limits alone, and it allocates nothing.
#include <catch2/catch.hpp>

#include <algorithm>
#include <limits>
#include <random>

#include "alloc_counter.hpp"
#include "gap/controller/cartesian_guard.hpp"
#include "servo_test_util.hpp"

using gap::controller::CartesianBounds;
using gap::controller::CartesianGuard;
using gap::controller::JointTrajectory;

namespace {

using Twist = Eigen::Matrix<double, 6, 1>;

CartesianBounds bounds_of(const gap::RobotModel& m) { return gap::controller::cartesian_bounds(m.cartesian()); }

// A joint velocity with a random direction, scaled so that its tool twist is `fraction` of
// the tighter Cartesian speed limit and every joint is within its own limit.
gap::JointVector inside(const gap::Kinematics& kin, const JointTrajectory& traj, const gap::JointVector& q,
                        const CartesianBounds& b, double fraction, std::mt19937* rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  gap::JointVector v(traj.num_joints());
  for (int i = 0; i < traj.num_joints(); ++i) v[i] = g(*rng);
  gap::Jacobian jac;
  kin.jacobian(q, &jac, nullptr);
  const Twist tw = jac * v;
  double s = fraction * std::min(b.linear_velocity / tw.head<3>().norm(), b.angular_velocity / tw.tail<3>().norm());
  for (int i = 0; i < traj.num_joints(); ++i) s = std::min(s, 0.99 * traj.limits(i).velocity / std::fabs(v[i]));
  return v * s;
}

// Run `ticks` steps toward targets that change every 100 ticks; guarded or not. `jerk`:
// the tool's jerk limits [m/s^3, rad/s^3] (gap6's own are above what its joints produce).
// Returns the worst ratios of the tool's speed, acceleration and jerk to those limits.
gap::controller::testing::CartesianChecker run(uint32_t seed, bool guarded, double lin_jerk = 200.0, double ang_jerk = 800.0,
                               int ticks = 1500) {
  const auto& model = gap::controller::testing::gap6();
  const gap::Kinematics kin(model);
  CartesianBounds b = bounds_of(model);
  b.linear_jerk = lin_jerk;
  b.angular_jerk = ang_jerk;
  gap::CartesianLimits limits = model.cartesian();
  limits.max_linear_jerk = lin_jerk;
  limits.max_angular_jerk = ang_jerk;
  gap::controller::testing::CartesianChecker check(model, limits);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  JointTrajectory traj;
  traj.configure(6, JointTrajectory::limits_from(model, 1.0, 1.0));
  gap::JointVector q0(6);
  for (int i = 0; i < 6; ++i) q0[i] = u(rng);
  traj.reset(q0);
  CartesianGuard guard(kin, b);
  gap::JointVector target(6), proposal(6), a_next(6);
  for (int k = 0; k < ticks; ++k) {
    if (k % 100 == 0) target = inside(kin, traj, traj.position(), b, 0.95, &rng);
    traj.propose(target, 1e-3, &proposal);
    if (guarded) guard.filter(traj, target, proposal, 1e-3, &a_next);
    else a_next = proposal;
    traj.advance(a_next, 1e-3);
    check.add(traj.position(), traj.velocity(), 1e-3);
  }
  return check;
}

}  // namespace

TEST_CASE("CartesianGuard: targets within the limits, the tool never beyond them on the way", "[guard][property]") {
  double unguarded = 0, unguarded_jerk = 0, guarded_lin = 0, guarded_ang = 0, guarded_acc = 0, guarded_jerk = 0;
  int exceeded_unguarded = 0;
  const uint32_t seeds = 100;
  for (uint32_t seed = 1; seed <= seeds; ++seed) {
    const gap::controller::testing::CartesianChecker free_run = run(seed, false);
    const gap::controller::testing::CartesianChecker w = run(seed, true);
    INFO("seed " << seed);
    REQUIRE(w.lin_v <= 1.0 + 1e-9);
    REQUIRE(w.ang_v <= 1.0 + 1e-9);
    REQUIRE(w.lin_a <= 1.0 + 1e-6);
    REQUIRE(w.ang_a <= 1.0 + 1e-6);
    REQUIRE(w.lin_j <= 1.0 + 1e-6);
    REQUIRE(w.ang_j <= 1.0 + 1e-6);
    unguarded = std::max(unguarded, std::max(free_run.lin_v, free_run.ang_v));
    if (std::max(free_run.lin_v, free_run.ang_v) > 1.0) ++exceeded_unguarded;
    unguarded_jerk = std::max({unguarded_jerk, free_run.lin_j, free_run.ang_j});
    guarded_lin = std::max(guarded_lin, w.lin_v);
    guarded_ang = std::max(guarded_ang, w.ang_v);
    guarded_acc = std::max({guarded_acc, w.lin_a, w.ang_a});
    guarded_jerk = std::max({guarded_jerk, w.lin_j, w.ang_j});
  }
  std::printf("guard: %u seeds; without it the tool exceeds the speed limit in %d (worst %.3f; jerk %.2f of the limit); with it "
              "worst linear %.4f angular %.4f speed, acceleration %.4f, jerk %.4f of the limits\n",
              seeds, exceeded_unguarded, unguarded, unguarded_jerk, guarded_lin, guarded_ang, guarded_acc, guarded_jerk);
  // The failure mode is real: the test would catch a guard that does nothing.
  CHECK(exceeded_unguarded > 0);
  CHECK(unguarded > 1.02);
  CHECK(unguarded_jerk > 1.2);  // the tool jerk limit used here binds
}

TEST_CASE("CartesianGuard: a step far from the limits is left alone", "[guard]") {
  const auto& model = gap::controller::testing::gap6();
  const gap::Kinematics kin(model);
  JointTrajectory traj;
  traj.configure(6, JointTrajectory::limits_from(model, 1.0, 1.0));
  gap::JointVector q(6);
  q << 0.0, -0.5, 1.0, 0.0, 0.8, 0.0;
  traj.reset(q);
  // Without a tool jerk limit: from rest, every joint starts at its full jerk, which together
  // exceeds gap6's tool jerk limit (the guard then shapes even a slow start).
  CartesianBounds b = bounds_of(model);
  b.linear_jerk = b.angular_jerk = std::numeric_limits<double>::infinity();
  CartesianGuard guard(kin, b);
  gap::JointVector target = gap::JointVector::Constant(6, 0.05), proposal(6), a_next(6);
  for (int k = 0; k < 300; ++k) {
    traj.propose(target, 1e-3, &proposal);
    REQUIRE(guard.filter(traj, target, proposal, 1e-3, &a_next) == 0u);
    REQUIRE(a_next == proposal);
    traj.advance(a_next, 1e-3);
  }
  CHECK(guard.counters().interventions == 0);
  CHECK(traj.velocity().isApprox(target, 1e-9));
}

TEST_CASE("CartesianGuard: the stop from a fast motion stays within the limits", "[guard]") {
  // Decelerating to rest joint by joint lets joints with higher limits stop first; when their
  // tool contributions cancelled the others', the tool speeds up on the way to rest.
  int tested = 0;
  for (uint32_t seed = 1; seed <= 50; ++seed) {
    const auto& model = gap::controller::testing::gap6();
    const gap::Kinematics kin(model);
    const CartesianBounds b = bounds_of(model);
    std::mt19937 rng(seed);
    JointTrajectory traj;
    traj.configure(6, JointTrajectory::limits_from(model, 1.0, 1.0));
    gap::JointVector q(6);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int i = 0; i < 6; ++i) q[i] = u(rng);
    traj.reset(q);
    CartesianGuard guard(kin, b);
    gap::JointVector cruise = inside(kin, traj, q, b, 0.95, &rng), proposal(6), a_next(6);
    gap::JointVector zero = gap::JointVector::Zero(6);
    gap::controller::testing::CartesianChecker check(model);
    for (int k = 0; k < 1500; ++k) {
      const gap::JointVector& target = k < 500 ? cruise : zero;
      traj.propose(target, 1e-3, &proposal);
      guard.filter(traj, target, proposal, 1e-3, &a_next);
      traj.advance(a_next, 1e-3);
      check.add(traj.position(), traj.velocity(), 1e-3);
    }
    INFO("seed " << seed);
    REQUIRE(std::max(check.lin_v, check.ang_v) <= 1.0 + 1e-9);
    CHECK(traj.at_rest(1e-6, 1e-3));  // it does stop (no stall at the boundary)
    ++tested;
  }
  CHECK(tested == 50);
}

TEST_CASE("CartesianGuard: no allocation, also when it works on every step", "[guard][alloc]") {
  const auto& model = gap::controller::testing::gap6();
  const gap::Kinematics kin(model);
  const CartesianBounds b = bounds_of(model);
  std::mt19937 rng(3);
  JointTrajectory traj;
  traj.configure(6, JointTrajectory::limits_from(model, 1.0, 1.0));
  traj.reset(gap::JointVector::Constant(6, 0.3));
  CartesianGuard guard(kin, b);
  std::vector<gap::JointVector> targets;
  for (int k = 0; k < 20; ++k) targets.push_back(inside(kin, traj, traj.position(), b, 3.0, &rng));  // beyond
  gap::JointVector proposal(6), a_next(6);
  gap::testing::AllocationCounter count;
  for (int k = 0; k < 2000; ++k) {
    const gap::JointVector& target = targets[static_cast<size_t>(k / 100)];
    traj.propose(target, 1e-3, &proposal);
    guard.filter(traj, target, proposal, 1e-3, &a_next);
    traj.advance(a_next, 1e-3);
  }
  const uint64_t allocations = count.total();
  CHECK(allocations == 0);
  CHECK(guard.counters().interventions > 100);
}
