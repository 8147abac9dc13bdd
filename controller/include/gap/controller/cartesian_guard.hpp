#pragma once
/// @file cartesian_guard.hpp
/// Keeps the commanded tool within the Cartesian speed, acceleration and jerk limits at
/// every tick, whatever the joint velocity target asks for.
///
/// Per-joint jerk-limited tracking reaches each joint's new velocity at its own pace, so
/// mid-transition the joints' contributions to the tool twist can add up beyond the limit
/// even when the start and the target are both within it (and a joint-by-joint stop can
/// speed the tool up where contributions cancelled). The guard closes that gap with an
/// invariant that keeps a safe continuation available:
///
///   v in K(q)  and  v + a T(a) / 2 in K(q),   T(a) = max(max_i |a_i| / jerk_i, |J a| / jerk_tool)
///   K(q) = { x : |J_lin(q) x| <= m v_lin, |J_ang(q) x| <= m v_ang, |x_i| <= v_max_i }
///
/// Bringing every joint's acceleration to zero in the same time T (jerk_i' = -a_i / T, within
/// each joint's and the tool's jerk limit) moves the joint velocity along the straight
/// segment from v to v + a T / 2, and the stop point does not move while it runs; K is
/// convex, so the continuation stays in it. Each tick the guard keeps the trajectory's own
/// step when the next state keeps the invariant and the tool acceleration (J a + dJ/dt v)
/// and jerk are within their limits (the common case). Otherwise it takes the best
/// admissible mix of that step, the synchronised continuation and a straight move toward
/// the target. If the state is already outside (J(q) moved more than the margin m and the
/// 20 ms look-ahead on dJ/dt v foresaw), it slows the whole joint velocity down along
/// itself. Joint limits come first: a joint that must brake for a position limit is pinned
/// to its brake, and a joint never leaves its velocity limit (counted as a conflict if that
/// costs a Cartesian limit).
///
/// Fixed-size storage; nothing allocates, nothing throws.

#include <cstdint>
#include <limits>

#include "gap/common/kinematics.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/trajectory.hpp"

namespace gap::controller {

/// Cartesian limits of the commanded tool (base frame).
struct CartesianBounds {
  double linear_velocity = 0.5;        ///< [m/s]
  double angular_velocity = 2.0;       ///< [rad/s]
  double linear_acceleration = 4.0;    ///< [m/s^2]
  double angular_acceleration = 15.0;  ///< [rad/s^2]
  double linear_jerk = std::numeric_limits<double>::infinity();   ///< [m/s^3]
  double angular_jerk = std::numeric_limits<double>::infinity();  ///< [rad/s^3]
};

/// The robot description's Cartesian limits, scaled by `scale` (ServoConfig::cartesian_scale).
CartesianBounds cartesian_bounds(const CartesianLimits& limits, double scale = 1.0) noexcept;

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
  /// closest to admissible) and returns kLimitCartesian if the proposal was changed, plus
  /// kLimitPosition if a joint brakes for a position limit in this step.
  uint32_t filter(const JointTrajectory& traj, const JointVector& dq_target,
                  const JointVector& proposal, double dt, JointVector* a_next) noexcept;

  const CartesianGuardCounters& counters() const noexcept { return counters_; }
  const CartesianBounds& bounds() const noexcept { return bounds_; }

 private:
  using Twist6 = Eigen::Matrix<double, 6, 1>;
  /// What every candidate of one step is judged against.
  struct Step {
    double dt = 1e-3;
    Jacobian jac;                             ///< at the next configuration
    Twist6 drift = Twist6::Zero();            ///< dJ/dt v there
    Twist6 tool_accel = Twist6::Zero();       ///< the tool acceleration now (for the jerk)
  };
  /// Worst ratios to the bounds after a candidate step (<= 1: admissible): speed covers the
  /// next velocity and the continuation's stop point (tool and joints), accel and jerk the
  /// tool.
  struct Excess {
    double speed = 0.0;
    double accel = 0.0;
    double jerk = 0.0;
  };
  Excess excess(const JointTrajectory& traj, const Step& step, const JointVector& a_next) const noexcept;
  /// T of the synchronised continuation from acceleration a: long enough for every joint's
  /// jerk limit and for the tool's.
  double continuation_time(const JointTrajectory& traj, const Jacobian& jac, const JointVector& a) const noexcept;
  void next_and_stop(const JointTrajectory& traj, const Jacobian& jac, const JointVector& a_next, double dt,
                     JointVector* v_next, JointVector* stop, double* t) const noexcept;

  // The state the last step led to, and the tool acceleration there.
  bool cache_valid_ = false;
  JointVector cache_q_, cache_v_, cache_a_;
  Twist6 cache_tool_accel_ = Twist6::Zero();
  const Kinematics& kin_;
  CartesianBounds bounds_;
  double margin_ = 0.98;
  CartesianGuardCounters counters_;
};

}  // namespace gap::controller
