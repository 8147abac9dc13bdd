// Differential IK: converges on reachable targets, degrades gracefully on unreachable and
// singular ones, respects soft limits.
#include <catch2/catch.hpp>

#include <random>

#include "gap/controller/diff_ik.hpp"
#include "servo_test_util.hpp"

using gap::controller::DiffIk;
using gap::controller::DiffIkConfig;
using gap::controller::JointTrajectory;
using gap::controller::Twist;

namespace {

struct IkRig {
  IkRig()
      : model(gap::controller::testing::gap6()),
        limits(JointTrajectory::limits_from(model, 1.0, 1.0)),
        ik(model, limits, DiffIkConfig{}) {}
  /// Iterate q += dq dt toward the pose target with gain k; returns the final error.
  Twist converge(gap::JointVector* q, const Eigen::Vector3d& p, const Eigen::Matrix3d& r, int iters,
                 double* max_step = nullptr) {
    gap::JointVector home = gap::JointVector::Zero(6);
    Twist e = Twist::Zero();
    for (int it = 0; it < iters; ++it) {
      const Eigen::Isometry3d t = ik.kinematics().forward(*q);
      e = gap::controller::pose_error(p, r, t.translation(), t.linear());
      // As the servo does: the commanded twist is clamped to the Cartesian limits.
      Twist tw = 10.0 * e;
      if (tw.head<3>().norm() > 0.5) tw.head<3>() *= 0.5 / tw.head<3>().norm();
      if (tw.tail<3>().norm() > 2.0) tw.tail<3>() *= 2.0 / tw.tail<3>().norm();
      gap::JointVector dq;
      ik.solve(*q, tw, home, &dq);
      REQUIRE(dq.allFinite());
      if (max_step != nullptr) *max_step = std::max(*max_step, dq.cwiseAbs().maxCoeff() * 0.01);
      *q += 0.01 * dq;
      for (int i = 0; i < 6; ++i) {
        const auto& l = limits[static_cast<size_t>(i)];
        (*q)[i] = std::min(std::max((*q)[i], l.lower), l.upper);
      }
    }
    const Eigen::Isometry3d t = ik.kinematics().forward(*q);
    return gap::controller::pose_error(p, r, t.translation(), t.linear());
  }
  const gap::RobotModel& model;
  std::array<gap::controller::AxisLimits, gap::kMaxJoints> limits;
  DiffIk ik;
};

}  // namespace

TEST_CASE("Jacobian matches finite differences of forward kinematics", "[ik]") {
  IkRig r;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  for (int trial = 0; trial < 20; ++trial) {
    gap::JointVector q(6);
    for (int i = 0; i < 6; ++i) q[i] = u(rng);
    gap::Jacobian jac;
    Eigen::Isometry3d t;
    r.ik.jacobian(q, &jac, &t);
    for (int i = 0; i < 6; ++i) {
      gap::JointVector q2 = q;
      q2[i] += 1e-7;
      const Eigen::Isometry3d t2 = r.ik.kinematics().forward(q2);
      const Eigen::Vector3d dp = (t2.translation() - t.translation()) / 1e-7;
      const Eigen::Vector3d dw = gap::rotation_log(t2.linear() * t.linear().transpose()) / 1e-7;
      CHECK((dp - jac.col(i).head<3>()).norm() < 1e-5);
      CHECK((dw - jac.col(i).tail<3>()).norm() < 1e-5);
    }
  }
}

TEST_CASE("IK converges on reachable targets from random starts", "[ik]") {
  IkRig r;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  int converged = 0;
  double worst = 0.0;
  const int trials = 100;
  for (int trial = 0; trial < trials; ++trial) {
    // A reachable target: FK of a random configuration near the start.
    gap::JointVector qt(6), q(6);
    for (int i = 0; i < 6; ++i) {
      qt[i] = u(rng);
      q[i] = qt[i] + 0.3 * u(rng);
    }
    // Keep the wrist away from its singularity (q5 = 0), where a local method is slow by
    // design (damping); the singular case has its own test.
    qt[4] = std::copysign(0.3 + std::fabs(qt[4]) * 0.5, qt[4]);
    const Eigen::Isometry3d target = r.ik.kinematics().forward(qt);
    const Twist e = r.converge(&q, target.translation(), target.linear(), 600);
    if (e.head<3>().norm() < 1e-4 && e.tail<3>().norm() < 1e-3) ++converged;
    // Near-singular targets (smallest singular value below the threshold) converge to a
    // damped, nearby solution: still within a few millimetres.
    worst = std::max(worst, e.head<3>().norm());
  }
  INFO("converged " << converged << " of " << trials);
  CHECK(converged >= 95);
  CHECK(worst < 5e-3);
}

TEST_CASE("IK degrades gracefully on an unreachable target", "[ik]") {
  IkRig r;
  gap::JointVector q = gap::JointVector::Zero(6);
  const Eigen::Matrix3d down = r.ik.kinematics().forward(q).linear();
  double max_step = 0.0;
  // 3 m away: far out of reach. The arm stretches toward it, stays finite and bounded.
  const Twist e = r.converge(&q, Eigen::Vector3d(3.0, 0.0, 0.35), down, 2000, &max_step);
  CHECK(q.allFinite());
  CHECK(e.allFinite());
  const Eigen::Isometry3d t = r.ik.kinematics().forward(q);
  CHECK(t.translation().x() > 0.5);  // it did reach toward the target
  CHECK(max_step < 0.2);             // bounded near the stretched singularity: |dq| <= ~|twist| / damping
}

TEST_CASE("IK stays bounded at a singularity (wrist aligned, arm stretched)", "[ik]") {
  IkRig r;
  // q5 = 0 aligns joints 4 and 6 (wrist singularity); q3 = -pi/2 stretches the arm up.
  gap::JointVector q(6);
  q << 0.0, 0.0, 0.0, 0.0, 0.0, 0.0;
  gap::controller::DiffIkResult res;
  gap::JointVector dq;
  Twist tw;
  tw << 0.0, 0.0, 0.0, 1.0, 0.0, 0.0;  // rotate about x: needs the singular wrist direction
  res = r.ik.solve(q, tw, gap::JointVector::Zero(6), &dq);
  CHECK(dq.allFinite());
  CHECK(dq.norm() < 50.0);
  q << 0.0, 0.0, -1.5707963, 0.0, 0.0, 0.0;
  tw << 0.3, 0.0, 0.0, 0.0, 0.0, 0.0;
  res = r.ik.solve(q, tw, gap::JointVector::Zero(6), &dq);
  CHECK(dq.allFinite());
  CHECK(dq.norm() < 50.0);
  CHECK(res.damping > 0.0);
}
