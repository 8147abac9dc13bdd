// The jerk-limited trajectory generator: braking distance, velocity tracking, and a
// randomized property test (hundreds of seeds) that no target sequence can push it past a
// position, velocity, acceleration or jerk limit.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "gap/controller/trajectory.hpp"
#include "servo_test_util.hpp"

using gap::controller::AxisLimits;
using gap::controller::braking_distance;
using gap::controller::JointTrajectory;
using gap::controller::track_velocity;

namespace {

// Braking distance by simulating the discrete tracker toward v = 0.
double simulated_braking(double v, double a, double amax, double jmax, double dt) {
  double p = 0.0, peak = 0.0;
  for (int k = 0; k < 200000; ++k) {
    const double ap = track_velocity(v, a, 0.0, amax, jmax, dt);
    const double j = (ap - a) / dt;
    p += v * dt + 0.5 * a * dt * dt + j * dt * dt * dt / 6.0;
    v += 0.5 * (a + ap) * dt;
    a = ap;
    peak = std::max(peak, p);
    if (std::fabs(v) < 1e-12 && std::fabs(a) < 1e-12) break;
  }
  return peak;
}

std::array<AxisLimits, gap::kMaxJoints> one_axis(double lo, double hi, double v, double a, double j) {
  std::array<AxisLimits, gap::kMaxJoints> l{};
  l[0] = AxisLimits{lo, hi, v, a, j};
  return l;
}

}  // namespace

TEST_CASE("braking distance matches the discrete braking it predicts", "[trajectory]") {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uv(-3.0, 3.0), ua(-8.0, 8.0);
  for (int trial = 0; trial < 500; ++trial) {
    const double v = uv(rng), a = ua(rng);
    const double predicted = braking_distance(v, a, 8.0, 200.0);
    const double simulated = simulated_braking(v, a, 8.0, 200.0, 1e-3);
    INFO("v " << v << " a " << a);
    // Continuous-time prediction vs 1 ms execution: within a tick of travel.
    CHECK(std::fabs(predicted - simulated) <= std::fabs(v) * 1e-3 + 1e-4);
  }
  CHECK(braking_distance(0.0, 0.0, 8.0, 200.0) == 0.0);
  CHECK(braking_distance(-1.0, 0.0, 8.0, 200.0) == 0.0);
  // v^2 / (2 a) plus the jerk phases: from 2 rad/s at 8 rad/s^2 and 200 rad/s^3.
  CHECK(braking_distance(2.0, 0.0, 8.0, 200.0) == Approx(0.25 + 2.0 * 0.04 / 2.0).epsilon(0.01));
}

TEST_CASE("velocity tracking reaches the target without overshoot or chatter", "[trajectory]") {
  JointTrajectory t;
  t.configure(1, one_axis(-100, 100, 3.0, 8.0, 200.0));
  gap::JointVector q0 = gap::JointVector::Zero(1), target(1);
  t.reset(q0);
  target << 2.0;
  double vmax_seen = 0.0;
  for (int k = 0; k < 1000; ++k) {
    t.step(target, 1e-3);
    vmax_seen = std::max(vmax_seen, t.velocity()[0]);
  }
  CHECK(t.velocity()[0] == Approx(2.0).margin(1e-9));
  CHECK(std::fabs(t.acceleration()[0]) < 1e-9);
  CHECK(vmax_seen <= 2.0 + 1e-9);
  target << 0.0;
  for (int k = 0; k < 1000; ++k) t.step(target, 1e-3);
  CHECK(t.at_rest(1e-9, 1e-9));
}

TEST_CASE("stops inside the soft position limit from full speed", "[trajectory]") {
  JointTrajectory t;
  t.configure(1, one_axis(-1.0, 1.0, 3.0, 8.0, 200.0));
  gap::JointVector q0(1), target(1);
  q0 << -0.9;
  t.reset(q0);
  target << 3.0;  // full speed toward the upper limit, forever
  double qmax = -10.0;
  for (int k = 0; k < 3000; ++k) {
    t.step(target, 1e-3);
    qmax = std::max(qmax, t.position()[0]);
  }
  CHECK(qmax <= 1.0 + 1e-6);
  CHECK(qmax > 0.98);  // and it did use the range
  CHECK(t.at_rest(1e-6, 1e-4));
}

TEST_CASE("starting outside the soft range: only motion back inside is allowed", "[trajectory]") {
  JointTrajectory t;
  t.configure(1, one_axis(-1.0, 1.0, 3.0, 8.0, 200.0));
  gap::JointVector q0(1), target(1);
  q0 << 1.2;
  t.reset(q0);
  target << 1.0;  // further out
  for (int k = 0; k < 200; ++k) t.step(target, 1e-3);
  CHECK(t.position()[0] <= 1.2 + 1e-9);
  target << -1.0;  // back in
  for (int k = 0; k < 1000; ++k) t.step(target, 1e-3);
  CHECK(t.position()[0] < 1.0);
}

TEST_CASE("property: random and hostile velocity targets never break a limit", "[trajectory][property]") {
  const auto& model = gap::controller::testing::gap6();
  const auto limits = JointTrajectory::limits_from(model, 1.0, 1.0);
  int seeds = 0;
  for (uint32_t seed = 1; seed <= 300; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::uniform_int_distribution<int> kind(0, 9);
    JointTrajectory t;
    t.configure(6, limits);
    gap::JointVector q0(6);
    for (int i = 0; i < 6; ++i) q0[i] = 0.9 * u(rng) * limits[static_cast<size_t>(i)].upper;
    t.reset(q0);
    gap::JointVector target = gap::JointVector::Zero(6);
    gap::arm_command_t cmd;
    cmd.q.resize(6);
    cmd.dq.resize(6);
    gap::controller::testing::LimitChecker check(model);
    for (int k = 0; k < 3000; ++k) {
      if (k % 50 == 0) {  // a new target every 50 ms: random, huge, NaN, Inf or zero
        for (int i = 0; i < 6; ++i) {
          const int c = kind(rng);
          const double v = limits[static_cast<size_t>(i)].velocity;
          target[i] = c < 5 ? 1.5 * v * u(rng) : c < 7 ? 1e6 * u(rng) : c == 7 ? NAN : c == 8 ? INFINITY : 0.0;
        }
      }
      t.step(target, 1e-3);
      for (int i = 0; i < 6; ++i) {
        cmd.q[static_cast<size_t>(i)] = t.position()[i];
        cmd.dq[static_cast<size_t>(i)] = t.velocity()[i];
      }
      check.add(cmd, 1e-3);
    }
    INFO("seed " << seed);
    REQUIRE(check.nonfinite == 0);
    REQUIRE(check.hard_violations == 0);
    REQUIRE(check.soft_excess <= 1e-6);
    REQUIRE(check.worst_v <= 1.0 + 1e-9);
    REQUIRE(check.worst_a <= 1.0 + 1e-9);
    REQUIRE(check.worst_j <= 1.0 + 1e-9);
    // Exact constant-jerk integration differs from the trapezoid by j dt^3 / 12 (< 4e-8 rad).
    REQUIRE(check.worst_pos_jump <= 5e-8);
    ++seeds;
  }
  CHECK(seeds == 300);
}
