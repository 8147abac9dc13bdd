#include "gap/controller/cartesian_guard.hpp"

#include <algorithm>
#include <cmath>

namespace gap::controller {

namespace {

constexpr int kBisections = 12;
// [s] how far ahead the drift of the tool twist is accounted for.
constexpr double kDriftHorizon = 0.02;

// Joint velocity after one step to a_next, and the stop point of the synchronised
// continuation from there (see the header).
inline void next_and_stop(const JointTrajectory& traj, const JointVector& a_next, double dt,
                          JointVector* v_next, JointVector* stop) noexcept {
  const int n = traj.num_joints();
  const JointVector& v = traj.velocity();
  const JointVector& a = traj.acceleration();
  double t = 0.0;
  for (int i = 0; i < n; ++i) t = std::max(t, std::fabs(a_next[i]) / traj.limits(i).jerk);
  v_next->resize(n);
  stop->resize(n);
  for (int i = 0; i < n; ++i) {
    (*v_next)[i] = v[i] + 0.5 * (a[i] + a_next[i]) * dt;
    (*stop)[i] = (*v_next)[i] + 0.5 * a_next[i] * t;
  }
}

// Acceleration box of one step: the jerk and acceleration limits around the current a.
inline void box(const JointTrajectory& traj, int i, double dt, double* lo, double* hi) noexcept {
  const AxisLimits& l = traj.limits(i);
  const double a = traj.acceleration()[i];
  *lo = std::max(a - l.jerk * dt, -l.acceleration);
  *hi = std::min(a + l.jerk * dt, l.acceleration);
}

}  // namespace

CartesianGuard::CartesianGuard(const Kinematics& kinematics, const CartesianBounds& bounds,
                               double margin) noexcept
    : kin_(kinematics), bounds_(bounds), margin_(std::min(std::max(margin, 1e-3), 1.0)) {}

CartesianGuard::Excess CartesianGuard::excess(const JointTrajectory& traj, const Jacobian& jac,
                                              const Twist6& drift, const JointVector& a_next,
                                              double dt) const noexcept {
  JointVector v_next, stop;
  next_and_stop(traj, a_next, dt, &v_next, &stop);
  Excess e;
  for (int i = 0; i < traj.num_joints(); ++i) {
    const double vmax = traj.limits(i).velocity;
    e.speed = std::max(e.speed, std::max(std::fabs(v_next[i]), std::fabs(stop[i])) / vmax);
  }
  const double vl = margin_ * bounds_.linear_velocity, va = margin_ * bounds_.angular_velocity;
  const double al = margin_ * bounds_.linear_acceleration, aa = margin_ * bounds_.angular_acceleration;
  // The tool twist also turns while the joint velocity is constant (drift = dJ/dt v): the
  // speed checks look kDriftHorizon past the continuation, so the guard starts slowing
  // down before the drift carries the twist over the limit.
  double t = 0.0;
  for (int i = 0; i < traj.num_joints(); ++i) t = std::max(t, std::fabs(a_next[i]) / traj.limits(i).jerk);
  const Twist6 tv = jac * v_next + drift * kDriftHorizon;
  const Twist6 ts = jac * stop + drift * (t + kDriftHorizon);
  const Twist6 ta = jac * a_next + drift;
  e.speed = std::max(e.speed, std::max(tv.head<3>().norm(), ts.head<3>().norm()) / vl);
  e.speed = std::max(e.speed, std::max(tv.tail<3>().norm(), ts.tail<3>().norm()) / va);
  e.accel = std::max(ta.head<3>().norm() / al, ta.tail<3>().norm() / aa);
  if (!std::isfinite(e.speed)) e.speed = 1e300;
  if (!std::isfinite(e.accel)) e.accel = 1e300;
  return e;
}

uint32_t CartesianGuard::filter(const JointTrajectory& traj, const JointVector& dq_target,
                                const JointVector& proposal, double dt, JointVector* a_next) noexcept {
  ++counters_.steps;
  const int n = traj.num_joints();
  *a_next = proposal;
  if (!(dt > 0.0) || n == 0) return 0;
  const JointVector& q = traj.position();
  const JointVector& v = traj.velocity();
  const JointVector& a = traj.acceleration();
  // The limits hold for the next state: its Jacobian (the step moves q by ~v dt).
  const JointVector q_next = q + v * dt + a * (0.5 * dt * dt);
  Jacobian jac, jac_ahead;
  kin_.jacobian(q_next, &jac, nullptr);
  // dJ/dt v by a finite difference along the motion (1 ms ahead).
  constexpr double h = 1e-3;
  const JointVector v_ahead = v + a * dt;
  kin_.jacobian(JointVector(q_next + v_ahead * h), &jac_ahead, nullptr);
  const Twist6 drift = (jac_ahead - jac) * v_ahead / h;
  auto excess = [&](const JointVector& cand) { return this->excess(traj, jac, drift, cand, dt); };
  const Excess e_prop = excess(proposal);
  if (e_prop.speed <= 1.0 && e_prop.accel <= 1.0) return 0;

  // The synchronised continuation: every acceleration reaches zero at the same time T.
  double t = 0.0;
  for (int i = 0; i < n; ++i) t = std::max(t, std::fabs(a[i]) / traj.limits(i).jerk);
  JointVector a_sync = t > dt ? JointVector(a * (1.0 - dt / t)) : JointVector(JointVector::Zero(n));

  // A straight move of the velocity toward the target, as steep as the step's box allows:
  // a(beta) = a_sync + beta (target - v), beta in [0, beta_max].
  JointVector err(n);
  for (int i = 0; i < n; ++i) {
    double vt = i < dq_target.size() && std::isfinite(dq_target[i]) ? dq_target[i] : 0.0;
    vt = std::min(std::max(vt, -traj.limits(i).velocity), traj.limits(i).velocity);
    err[i] = vt - v[i];
  }
  auto steepest = [&](const JointVector& dir) {
    double b = 1.0 / dt;  // never more than closing the error within one step
    for (int i = 0; i < n; ++i) {
      double lo = 0.0, hi = 0.0;
      box(traj, i, dt, &lo, &hi);
      if (dir[i] > 1e-12) b = std::min(b, std::max(0.0, (hi - a_sync[i]) / dir[i]));
      if (dir[i] < -1e-12) b = std::min(b, std::max(0.0, (lo - a_sync[i]) / dir[i]));
    }
    return JointVector(a_sync + b * dir);
  };
  // How far the continuation after a candidate ends from the target (joint units scaled by
  // the velocity limits): of two admissible candidates, the one closer to the target wins.
  auto distance = [&](const JointVector& cand) {
    JointVector v_next, stop;
    next_and_stop(traj, cand, dt, &v_next, &stop);
    double d = 0.0;
    for (int i = 0; i < n; ++i) {
      const double e = (stop[i] - (v[i] + err[i])) / traj.limits(i).velocity;
      d += e * e;
    }
    return d;
  };

  // Joints that must brake for a position limit are pinned to their brake in every
  // candidate, so the search below works around them rather than being overridden after.
  JointVector pin_value = JointVector::Zero(n);
  bool any_pinned = false;
  std::array<bool, kMaxJoints> pinned{};
  for (int i = 0; i < n; ++i) {
    if (!traj.stoppable(i, a_sync[i], dt)) {
      pinned[static_cast<size_t>(i)] = true;
      pin_value[i] = traj.braking_acceleration(i, dt);
      any_pinned = true;
    }
  }
  auto pin = [&](JointVector c) {
    for (int i = 0; any_pinned && i < n; ++i)
      if (pinned[static_cast<size_t>(i)]) c[i] = pin_value[i];
    return c;
  };
  a_sync = pin(a_sync);
  const JointVector a_toward = pin(steepest(err));
  const JointVector a_prop = pin(proposal);
  const Excess e_sync = excess(a_sync);
  // The tool acceleration is never made worse than the continuation's own (it may start
  // above the limit when the drift alone exceeds it).
  const double accel_cap = std::max(1.0, e_sync.accel);
  auto ok = [&](const JointVector& c) {
    const Excess e = excess(c);
    return e.speed <= 1.0 && e.accel <= accel_cap;
  };
  auto accel_ok = [&](const JointVector& c) { return excess(c).accel <= accel_cap; };
  // Largest s in [0, 1] with from + s (to - from) passing `pred`, given `from` passes.
  auto bisect = [&](const JointVector& from, const JointVector& to, const auto& pred) {
    if (pred(to)) return to;
    double lo = 0.0, hi = 1.0;
    for (int k = 0; k < kBisections; ++k) {
      const double mid = 0.5 * (lo + hi);
      if (pred(JointVector(from + mid * (to - from)))) lo = mid;
      else hi = mid;
    }
    return JointVector(from + lo * (to - from));
  };
  if (e_sync.speed <= 1.0) {
    const JointVector blend = bisect(a_sync, a_prop, ok);
    const JointVector direct = bisect(a_sync, a_toward, ok);
    *a_next = distance(blend) <= distance(direct) ? blend : direct;
  } else {
    // Outside the invariant already (J(q) turned the twist faster than the margin and the
    // drift term foresaw, or the state came from elsewhere): slow the whole joint velocity
    // down along itself, which shrinks every tool twist component, as steeply as the joint
    // limits and the tool acceleration limit allow, until the invariant holds again. (One
    // step of it barely changes the speed; judged step by step, coasting would look as good.)
    ++counters_.recoveries;
    *a_next = bisect(a_sync, pin(steepest(JointVector(-v))), accel_ok);
  }
  // Joint limits come first: a joint keeps its velocity limit, and one that must brake for a
  // position limit brakes.
  bool overridden = false;
  for (int i = 0; i < n; ++i) {
    const double kept = traj.keep_velocity(i, (*a_next)[i], dt);
    if (std::fabs(kept - (*a_next)[i]) > 1e-9) {
      (*a_next)[i] = kept;
      overridden = true;
    }
    if (!traj.stoppable(i, (*a_next)[i], dt)) {
      (*a_next)[i] = traj.braking_acceleration(i, dt);
      overridden = true;
    }
  }
  if (overridden && excess(*a_next).speed > 1.0) ++counters_.conflicts;
  ++counters_.interventions;
  return kLimitCartesian;
}

}  // namespace gap::controller
