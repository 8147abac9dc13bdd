#pragma once
/// @file cartesian_guard.hpp
/// Keeps the commanded tool inside the Cartesian speed and acceleration limits at every tick,
/// whatever the joint velocity target asks for.
///
/// Per-joint jerk-limited tracking reaches each joint's new velocity at its own pace, so
/// mid-transition the joints' contributions to the tool twist can add up beyond the limit
/// even when the start and the target are both within it. The guard closes that gap with
/// an invariant that makes a safe continuation always available:
///
///   v in K(q)  and  v + a T(a) / 2 in K(q),   T(a) = max_i |a_i| / jerk_i,
///
/// with K(q) = { x : |J_lin(q) x| <= m v_lin, |J_ang(q) x| <= m v_ang, |x_i| <= v_max_i }.
/// Bringing every joint's acceleration to zero in the same time T (jerk_i' = -a_i / T <=
/// jerk_i) moves the joint velocity along the straight segment from v to v + a T / 2; K is
/// convex, so the whole continuation stays in it, and the stop point does not move while it
/// runs. Each tick the guard keeps the trajectory's own proposal when the next state keeps the
/// invariant (the common case) and otherwise takes the best admissible mix of the proposal,
/// that synchronised continuation and a straight move toward the target. The tool
/// acceleration J a is kept within the Cartesian acceleration limits the same way (the
/// continuation only shrinks a). Joints that must brake for a position limit always do
/// (position limits are physical; a conflict is counted).
///
/// The margin m (< 1) absorbs the change of J(q) while the continuation runs. Fixed-size
/// storage; nothing allocates, nothing throws.

#include <cstdint>

#include "gap/common/kinematics.hpp"
#include "gap/controller/trajectory.hpp"

namespace gap::controller {

/// Cartesian limits of the commanded tool (base frame).
struct CartesianBounds {
  double linear_velocity = 0.5;        ///< [m/s]
  double angular_velocity = 2.0;       ///< [rad/s]
  double linear_acceleration = 4.0;    ///< [m/s^2]
  double angular_acceleration = 15.0;  ///< [rad/s^2]
};

/// What the guard did since construction.
struct CartesianGuardCounters {
  uint64_t steps = 0;          ///< filter() calls
  uint64_t interventions = 0;  ///< steps whose proposal was replaced
  uint64_t recoveries = 0;     ///< steps that started outside the invariant (moved back toward it)
  uint64_t conflicts = 0;      ///< steps where a position-limit brake overrode the Cartesian limit
};

class CartesianGuard {
 public:
  /// `margin` in (0, 1]: the fraction of the limits the invariant uses.
  CartesianGuard(const Kinematics& kinematics, const CartesianBounds& bounds,
                 double margin = 0.95) noexcept;

  /// Choose the next joint accelerations for `traj`, given its proposal (from
  /// JointTrajectory::propose) and the velocity target. Writes `a_next` (admissible, or the
  /// closest to admissible) and returns kLimitCartesian if the proposal was changed.
  uint32_t filter(const JointTrajectory& traj, const JointVector& dq_target,
                  const JointVector& proposal, double dt, JointVector* a_next) noexcept;

  const CartesianGuardCounters& counters() const noexcept { return counters_; }
  const CartesianBounds& bounds() const noexcept { return bounds_; }

 private:
  using Twist6 = Eigen::Matrix<double, 6, 1>;
  /// Worst ratios to the bounds after a candidate step (<= 1: admissible): speed covers the
  /// next velocity and the continuation's stop point (tool and joints), accel the tool.
  struct Excess {
    double speed = 0.0;
    double accel = 0.0;
  };
  Excess excess(const JointTrajectory& traj, const Jacobian& jac, const Twist6& drift,
                const JointVector& a_next, double dt) const noexcept;

  const Kinematics& kin_;
  CartesianBounds bounds_;
  double margin_ = 0.98;
  CartesianGuardCounters counters_;
};

}  // namespace gap::controller
