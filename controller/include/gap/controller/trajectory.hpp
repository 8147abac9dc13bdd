#pragma once
/// @file trajectory.hpp
/// Our own online trajectory generator: per joint, a jerk-limited tracker of a velocity
/// target that never exceeds the position, velocity, acceleration and jerk limits, because
/// every step keeps the state inside the set from which a limit-respecting stop is still
/// possible (a braking-distance check, as in online trajectory generators like ruckig,
/// but simpler: we track a velocity target rather than solving time-optimal positioning).
/// The output is continuous in position, velocity and acceleration by construction, so a
/// new target (a chunk seam, a teleport request, an expiry) can never cause a jump.
/// Fixed-size storage; nothing allocates, nothing throws.

#include <array>
#include <cstdint>

#include "gap/common/kinematics.hpp"
#include "gap/common/robot_model.hpp"

namespace gap::controller {

/// Limits of one joint as the trajectory generator enforces them.
struct AxisLimits {
  double lower = -1.0;        ///< [rad] soft lower limit (URDF lower + margin)
  double upper = 1.0;         ///< [rad] soft upper limit (URDF upper - margin)
  double velocity = 1.0;      ///< [rad/s]
  double acceleration = 1.0;  ///< [rad/s^2]
  double jerk = 1.0;          ///< [rad/s^3]
};

/// Bits returned by JointTrajectory::step: which limit shaped this step.
enum LimitFlag : uint32_t {
  kLimitNone = 0,
  kLimitVelocity = 1u << 0,      ///< the velocity target was clamped to the velocity limit
  kLimitAcceleration = 1u << 1,  ///< acceleration saturated
  kLimitJerk = 1u << 2,          ///< jerk saturated
  kLimitPosition = 1u << 3,      ///< braking for a position limit
  kLimitCartesian = 1u << 4,     ///< CartesianGuard replaced the per-joint step
};

/// Forward distance [rad] still covered when braking from velocity v and acceleration a to
/// rest with acceleration limit amax and jerk limit jmax (continuous time, time-optimal
/// profile). 0 if the motion is already away from the forward direction.
double braking_distance(double v, double a, double amax, double jmax) noexcept;

/// Acceleration to reach after one step of dt [s] so that the velocity approaches v_target
/// as fast as the limits allow without overshoot (discrete-time, deadbeat when the jerk
/// limit is not binding). The result respects |a'| <= amax and |a' - a| <= jmax dt.
double track_velocity(double v, double a, double v_target, double amax, double jmax,
                      double dt) noexcept;

/// The commanded joint trajectory: position, velocity, acceleration of each joint,
/// advanced one tick at a time toward a joint velocity target.
class JointTrajectory {
 public:
  JointTrajectory() = default;
  /// Limits per joint; `n` <= kMaxJoints.
  void configure(int n, const std::array<AxisLimits, kMaxJoints>& limits) noexcept;
  /// Soft limits from the robot description: URDF limits narrowed by position_margin,
  /// velocity scaled by velocity_scale, acceleration and jerk by acceleration_scale.
  static std::array<AxisLimits, kMaxJoints> limits_from(const RobotModel& model,
                                                         double velocity_scale,
                                                         double acceleration_scale) noexcept;

  /// At rest at q (velocity and acceleration zero).
  void reset(const JointVector& q) noexcept;
  /// Advance by dt [s] (> 0) toward the joint velocity target dq_target (entries non-finite
  /// are treated as 0). Returns the LimitFlag bits that shaped the step.
  uint32_t step(const JointVector& dq_target, double dt) noexcept;
  /// The acceleration each joint would reach after one step toward dq_target (what step()
  /// does, without doing it): a caller with constraints across joints (CartesianGuard) may
  /// replace it before advance().
  uint32_t propose(const JointVector& dq_target, double dt, JointVector* a_next) const noexcept;
  /// Advance by dt to the accelerations a_next (clamped to the jerk and acceleration limits).
  void advance(const JointVector& a_next, double dt) noexcept;
  /// True if joint i, stepped to acceleration a_next, can still stop inside its soft range.
  bool stoppable(int i, double a_next, double dt) const noexcept;
  /// a_next for joint i, lowered where the jerk limit allows so that |velocity| stays within
  /// its limit after the step.
  double keep_velocity(int i, double a_next, double dt) const noexcept;
  /// True if joint i, moving toward a position limit, could not stop before it decelerating
  /// at only `fraction` of its acceleration limit (it will need its brake soon).
  bool near_limit(int i, double fraction) const noexcept;
  /// The acceleration that brakes joint i toward rest as fast as its limits allow.
  double braking_acceleration(int i, double dt) const noexcept;
  /// Freeze at the current position with zero velocity and acceleration (e-stop hold).
  void freeze() noexcept;
  /// True if every joint's |velocity| <= v_tol and |acceleration| <= a_tol.
  bool at_rest(double v_tol = 1e-6, double a_tol = 1e-4) const noexcept;

  int num_joints() const noexcept { return n_; }
  const JointVector& position() const noexcept { return q_; }
  const JointVector& velocity() const noexcept { return v_; }
  const JointVector& acceleration() const noexcept { return a_; }
  const AxisLimits& limits(int i) const noexcept { return lim_[static_cast<size_t>(i)]; }

 private:
  int n_ = 0;
  std::array<AxisLimits, kMaxJoints> lim_{};
  JointVector q_, v_, a_;
};

}  // namespace gap::controller
