#include "gap/controller/trajectory.hpp"

#include <algorithm>
#include <cmath>

namespace gap::controller {

namespace {

// Exact integration of constant jerk j over t from (v, a): displacement.
inline double disp(double v, double a, double j, double t) noexcept {
  return v * t + 0.5 * a * t * t + j * t * t * t / 6.0;
}

inline double clampd(double x, double lo, double hi) noexcept { return std::min(std::max(x, lo), hi); }

}  // namespace

double braking_distance(double v, double a, double amax, double jmax) noexcept {
  // Velocity reached if the acceleration is brought to zero at full jerk right now.
  const double s = v + a * std::fabs(a) / (2.0 * jmax);
  if (s <= 0.0) {
    if (v > 0.0 && a < 0.0) {
      // Already decelerating hard enough: velocity crosses zero while a ramps back up.
      const double disc = std::max(0.0, a * a - 2.0 * jmax * v);
      const double t = (-a - std::sqrt(disc)) / jmax;
      return std::max(0.0, disp(v, a, jmax, t));
    }
    return 0.0;
  }
  // Three phases: jerk -J to the peak deceleration ap, hold it (if saturated), jerk +J to 0.
  double ap = -std::sqrt(0.5 * (a * a + 2.0 * jmax * v));
  ap = std::max(ap, -amax);
  const double t1 = std::max(0.0, (a - ap) / jmax);
  const double p1 = disp(v, a, -jmax, t1);
  const double v1 = v + a * t1 - 0.5 * jmax * t1 * t1;
  const double t2 = std::max(0.0, (v1 - ap * ap / (2.0 * jmax)) / -ap);
  const double p2 = v1 * t2 + 0.5 * ap * t2 * t2;
  const double v2 = v1 + ap * t2;
  const double t3 = -ap / jmax;
  const double p3 = disp(v2, ap, jmax, t3);
  return std::max(0.0, p1 + p2 + p3);
}

double track_velocity(double v, double a, double v_target, double amax, double jmax,
                      double dt) noexcept {
  // After the step v' = v + (a + a') dt / 2. Choose a' so that bringing the acceleration
  // from a' back to zero at full jerk ends exactly at v_target. That ramp adds
  // a'|a'| / (2J) to the velocity, or a' dt / 2 when one step suffices (|a'| <= J dt);
  // so solve a' dt/2 + ramp(a') = -c, an odd, increasing function of a'.
  const double c = v + 0.5 * a * dt - v_target;
  double ap = 0.0;
  if (std::fabs(c) <= jmax * dt * dt) {
    ap = -c / dt;  // small: two-step deadbeat, no acceleration chatter at the target
  } else {
    const double t = std::fabs(c);
    ap = -std::copysign(2.0 * t / (0.5 * dt + std::sqrt(0.25 * dt * dt + 2.0 * t / jmax)), c);
  }
  ap = clampd(ap, a - jmax * dt, a + jmax * dt);
  return clampd(ap, -amax, amax);
}

void JointTrajectory::configure(int n, const std::array<AxisLimits, kMaxJoints>& limits) noexcept {
  n_ = std::min(std::max(n, 0), kMaxJoints);
  lim_ = limits;
  q_.setZero(n_);
  v_.setZero(n_);
  a_.setZero(n_);
}

std::array<AxisLimits, kMaxJoints> JointTrajectory::limits_from(const RobotModel& model,
                                                                 double velocity_scale,
                                                                 double acceleration_scale) noexcept {
  std::array<AxisLimits, kMaxJoints> out{};
  const int n = std::min(model.num_joints(), kMaxJoints);
  for (int i = 0; i < n; ++i) {
    const JointLimits& l = model.joints()[static_cast<size_t>(i)].limits;
    AxisLimits& o = out[static_cast<size_t>(i)];
    double margin = model.position_margin();
    // A margin that would close the range entirely is reduced to a third of it.
    margin = std::min(margin, (l.upper - l.lower) / 3.0);
    o.lower = l.lower + margin;
    o.upper = l.upper - margin;
    o.velocity = l.velocity * velocity_scale;
    o.acceleration = l.acceleration * acceleration_scale;
    o.jerk = l.jerk * acceleration_scale;
  }
  return out;
}

void JointTrajectory::reset(const JointVector& q) noexcept {
  q_ = q.head(n_);
  v_.setZero(n_);
  a_.setZero(n_);
}

void JointTrajectory::freeze() noexcept {
  v_.setZero(n_);
  a_.setZero(n_);
}

bool JointTrajectory::at_rest(double v_tol, double a_tol) const noexcept {
  for (int i = 0; i < n_; ++i)
    if (std::fabs(v_[i]) > v_tol || std::fabs(a_[i]) > a_tol) return false;
  return true;
}

namespace {

// State after one step of dt from (q, v, a) ending at acceleration a_next (constant jerk).
inline void integrate(double q, double v, double a, double a_next, double dt, double* qn,
                      double* vn) noexcept {
  *qn = q + disp(v, a, (a_next - a) / dt, dt);
  *vn = v + 0.5 * (a + a_next) * dt;
}

}  // namespace

bool JointTrajectory::stoppable(int i, double a_next, double dt) const noexcept {
  const AxisLimits& l = lim_[static_cast<size_t>(i)];
  const double q = q_[i], v = v_[i], a = a_[i];
  double qn = 0.0, vn = 0.0;
  integrate(q, v, a, a_next, dt, &qn, &vn);
  // The next state must still be able to stop inside the soft range (or, when already
  // outside it, must not reach further out than the current state). The one-tick slack
  // covers the difference between the continuous braking profile and its discrete execution.
  auto peak_hi = [&](double qq, double vv, double aa) {
    return qq + braking_distance(vv, aa, l.acceleration, l.jerk) + std::max(vv, 0.0) * dt;
  };
  auto peak_lo = [&](double qq, double vv, double aa) {
    return qq - braking_distance(-vv, -aa, l.acceleration, l.jerk) + std::min(vv, 0.0) * dt;
  };
  return peak_hi(qn, vn, a_next) <= std::max(l.upper, peak_hi(q, v, a)) &&
         peak_lo(qn, vn, a_next) >= std::min(l.lower, peak_lo(q, v, a));
}

bool JointTrajectory::near_limit(int i, double fraction) const noexcept {
  const AxisLimits& l = lim_[static_cast<size_t>(i)];
  const double q = q_[i], v = v_[i], a = a_[i];
  const double amax = fraction * l.acceleration;
  if (v > 0.0) return q + braking_distance(v, a, amax, l.jerk) > l.upper;
  if (v < 0.0) return q - braking_distance(-v, -a, amax, l.jerk) < l.lower;
  return false;
}

double JointTrajectory::keep_velocity(int i, double a_next, double dt) const noexcept {
  const AxisLimits& l = lim_[static_cast<size_t>(i)];
  const double v = v_[i], a = a_[i];
  // Keep |v'| <= vmax where the jerk limit allows (a tracker can overshoot by ~J dt^2).
  const double ap_vmax = 2.0 * (l.velocity - v) / dt - a;
  const double ap_vmin = 2.0 * (-l.velocity - v) / dt - a;
  // Approaching the limit no faster than the tracker would toward the limit itself, so the
  // acceleration can still come back to zero in time (the tracker is monotone in its target).
  const double hi = track_velocity(v, a, l.velocity, l.acceleration, l.jerk, dt);
  const double lo = track_velocity(v, a, -l.velocity, l.acceleration, l.jerk, dt);
  double ap = std::min(std::max(a_next, lo), hi);
  ap = std::max(std::min(ap, ap_vmax), std::max(ap_vmin, a - l.jerk * dt));
  return std::min(ap, a + l.jerk * dt);
}

double JointTrajectory::braking_acceleration(int i, double dt) const noexcept {
  const AxisLimits& l = lim_[static_cast<size_t>(i)];
  return track_velocity(v_[i], a_[i], 0.0, l.acceleration, l.jerk, dt);
}

uint32_t JointTrajectory::propose(const JointVector& dq_target, double dt,
                                  JointVector* a_next) const noexcept {
  uint32_t flags = kLimitNone;
  a_next->resize(n_);
  if (!(dt > 0.0)) {
    *a_next = a_;
    return flags;
  }
  for (int i = 0; i < n_; ++i) {
    const AxisLimits& l = lim_[static_cast<size_t>(i)];
    const double v = v_[i], a = a_[i];
    double vt = i < dq_target.size() ? dq_target[i] : 0.0;
    if (!std::isfinite(vt)) vt = 0.0;
    if (std::fabs(vt) > l.velocity) {
      vt = std::copysign(l.velocity, vt);
      flags |= kLimitVelocity;
    }
    double ap = keep_velocity(i, track_velocity(v, a, vt, l.acceleration, l.jerk, dt), dt);
    if (!stoppable(i, ap, dt)) {
      ap = braking_acceleration(i, dt);
      flags |= kLimitPosition;
    }
    if (std::fabs(ap) >= l.acceleration * (1.0 - 1e-9)) flags |= kLimitAcceleration;
    if (std::fabs(ap - a) >= l.jerk * dt * (1.0 - 1e-9)) flags |= kLimitJerk;
    (*a_next)[i] = ap;
  }
  return flags;
}

void JointTrajectory::advance(const JointVector& a_next, double dt) noexcept {
  if (!(dt > 0.0)) return;
  for (int i = 0; i < n_; ++i) {
    const AxisLimits& l = lim_[static_cast<size_t>(i)];
    // Whatever the caller chose, the step stays within the acceleration and jerk limits.
    double ap = i < a_next.size() && std::isfinite(a_next[i]) ? a_next[i] : a_[i];
    ap = clampd(ap, a_[i] - l.jerk * dt, a_[i] + l.jerk * dt);
    ap = clampd(ap, -l.acceleration, l.acceleration);
    double qn = 0.0, vn = 0.0;
    integrate(q_[i], v_[i], a_[i], ap, dt, &qn, &vn);
    q_[i] = qn;
    v_[i] = vn;
    a_[i] = ap;
  }
}

uint32_t JointTrajectory::step(const JointVector& dq_target, double dt) noexcept {
  JointVector a_next;
  const uint32_t flags = propose(dq_target, dt, &a_next);
  advance(a_next, dt);
  return flags;
}

}  // namespace gap::controller
