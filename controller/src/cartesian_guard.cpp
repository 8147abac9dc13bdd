#include "gap/controller/cartesian_guard.hpp"

#include <algorithm>
#include <cmath>

namespace gap::controller {

namespace {

constexpr int kBisections = 12;
// [s] how far ahead the drift of the tool twist (dJ/dt v) is accounted for.
constexpr double kDriftHorizon = 0.02;
// [s] step of the finite difference that gives dJ/dt v.
constexpr double kDriftStep = 1e-3;
// A joint that could not stop before its position limit at this fraction of its
// acceleration limit is "approaching" it.
constexpr double kApproachFraction = 0.5;

// Acceleration box of one step: the jerk and acceleration limits around the current a.
inline void box(const JointTrajectory& traj, int i, double dt, double* lo, double* hi) noexcept {
  const AxisLimits& l = traj.limits(i);
  const double a = traj.acceleration()[i];
  *lo = std::max(a - l.jerk * dt, -l.acceleration);
  *hi = std::min(a + l.jerk * dt, l.acceleration);
}

}  // namespace

CartesianBounds cartesian_bounds(const CartesianLimits& c, double scale) noexcept {
  CartesianBounds b;
  b.linear_velocity = c.max_linear_velocity * scale;
  b.angular_velocity = c.max_angular_velocity * scale;
  b.linear_acceleration = c.max_linear_acceleration * scale;
  b.angular_acceleration = c.max_angular_acceleration * scale;
  b.linear_jerk = c.max_linear_jerk * scale;
  b.angular_jerk = c.max_angular_jerk * scale;
  return b;
}

CartesianGuard::CartesianGuard(const Kinematics& kinematics, const CartesianBounds& bounds,
                               double margin) noexcept
    : kin_(kinematics), bounds_(bounds), margin_(std::min(std::max(margin, 1e-3), 1.0)) {}

double CartesianGuard::continuation_time(const JointTrajectory& traj, const Jacobian& jac,
                                         const JointVector& a) const noexcept {
  double t = 0.0;
  for (int i = 0; i < traj.num_joints(); ++i) t = std::max(t, std::fabs(a[i]) / traj.limits(i).jerk);
  // Also slow enough for the tool's jerk limits (J a / T is the continuation's tool jerk).
  const Twist6 ta = jac * a;
  t = std::max(t, ta.head<3>().norm() / (margin_ * bounds_.linear_jerk));
  t = std::max(t, ta.tail<3>().norm() / (margin_ * bounds_.angular_jerk));
  return t;
}

void CartesianGuard::next_and_stop(const JointTrajectory& traj, const Jacobian& jac,
                                   const JointVector& a_next, double dt, JointVector* v_next,
                                   JointVector* stop, double* t) const noexcept {
  const int n = traj.num_joints();
  const JointVector& v = traj.velocity();
  const JointVector& a = traj.acceleration();
  *t = continuation_time(traj, jac, a_next);
  v_next->resize(n);
  stop->resize(n);
  for (int i = 0; i < n; ++i) {
    (*v_next)[i] = v[i] + 0.5 * (a[i] + a_next[i]) * dt;
    (*stop)[i] = (*v_next)[i] + 0.5 * a_next[i] * *t;
  }
}

CartesianGuard::Excess CartesianGuard::excess(const JointTrajectory& traj, const Step& s,
                                              const JointVector& a_next) const noexcept {
  JointVector v_next, stop;
  double t = 0.0;
  next_and_stop(traj, s.jac, a_next, s.dt, &v_next, &stop, &t);
  Excess e;
  for (int i = 0; i < traj.num_joints(); ++i) {
    const double vmax = traj.limits(i).velocity;
    e.speed = std::max(e.speed, std::max(std::fabs(v_next[i]), std::fabs(stop[i])) / vmax);
  }
  const double m = margin_;
  // The tool twist also turns while the joint velocity is constant (drift = dJ/dt v): the
  // speed checks look kDriftHorizon past the continuation, so the guard starts slowing
  // down before the drift carries the twist over the limit.
  const Twist6 tv = s.jac * v_next + s.drift * kDriftHorizon;
  const Twist6 ts = s.jac * stop + s.drift * (t + kDriftHorizon);
  const Twist6 ta = s.jac * a_next + s.drift;  // the tool acceleration after the step
  const Twist6 tj = (ta - s.tool_accel) / s.dt;
  e.speed = std::max(e.speed, std::max(tv.head<3>().norm(), ts.head<3>().norm()) / (m * bounds_.linear_velocity));
  e.speed = std::max(e.speed, std::max(tv.tail<3>().norm(), ts.tail<3>().norm()) / (m * bounds_.angular_velocity));
  e.accel = std::max(ta.head<3>().norm() / (m * bounds_.linear_acceleration),
                     ta.tail<3>().norm() / (m * bounds_.angular_acceleration));
  e.jerk = std::max(tj.head<3>().norm() / (m * bounds_.linear_jerk), tj.tail<3>().norm() / (m * bounds_.angular_jerk));
  if (!std::isfinite(e.speed)) e.speed = 1e300;
  if (!std::isfinite(e.accel)) e.accel = 1e300;
  if (!std::isfinite(e.jerk)) e.jerk = 1e300;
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
  Step s;
  s.dt = dt;
  // The tool acceleration now: J a + dJ/dt v (dJ/dt v by a finite difference along v). When
  // the trajectory continued from the last step, it is what that step computed for its next
  // state (the same formula, so the jerk compares like with like; two Jacobians saved).
  Jacobian jac_ahead;
  if (cache_valid_ && cache_a_ == a && (cache_v_ - v).cwiseAbs().maxCoeff() <= 1e-12 &&
      (cache_q_ - q).cwiseAbs().maxCoeff() <= 1e-6) {
    s.tool_accel = cache_tool_accel_;
  } else {
    Jacobian jac_now;
    kin_.jacobian(q, &jac_now, nullptr);
    kin_.jacobian(JointVector(q + v * kDriftStep), &jac_ahead, nullptr);
    s.tool_accel = jac_now * a + (jac_ahead - jac_now) * v / kDriftStep;
  }
  // The limits hold for the next state: its Jacobian (the step moves q by ~v dt) and drift.
  const JointVector q_next = q + v * dt + a * (0.5 * dt * dt);
  const JointVector v_ahead = v + a * dt;
  kin_.jacobian(q_next, &s.jac, nullptr);
  kin_.jacobian(JointVector(q_next + v_ahead * kDriftStep), &jac_ahead, nullptr);
  s.drift = (jac_ahead - s.jac) * v_ahead / kDriftStep;
  // Whatever this step chooses, remember the state it leads to.
  struct Remember {
    CartesianGuard* self;
    const Step* step;
    const JointVector* q_next;
    const JointVector* v;
    const JointVector* a;
    const JointVector* chosen;
    ~Remember() {
      self->cache_valid_ = true;
      self->cache_q_ = *q_next;
      self->cache_v_ = *v + 0.5 * (*a + *chosen) * step->dt;
      self->cache_a_ = *chosen;
      self->cache_tool_accel_ = step->jac * *chosen + step->drift;
    }
  } remember{this, &s, &q_next, &v, &a, a_next};
  auto excess = [&](const JointVector& cand) { return this->excess(traj, s, cand); };
  const Excess e_prop = excess(proposal);
  // A joint heading for its position limit fast enough to need its brake soon: the whole
  // arm starts slowing along the ray now, so that the brake, when it comes, is gentle.
  bool approaching = false;
  for (int i = 0; i < n; ++i) approaching = approaching || traj.near_limit(i, kApproachFraction);
  if (!approaching && e_prop.speed <= 1.0 && e_prop.accel <= 1.0 && e_prop.jerk <= 1.0) return 0;

  // The synchronised continuation: every acceleration reaches zero at the same time T.
  const double t = continuation_time(traj, s.jac, a);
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
    double tc = 0.0;
    next_and_stop(traj, s.jac, cand, dt, &v_next, &stop, &tc);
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
  // A joint braking for its position limit changes the tool twist on its own; the others
  // then head for rest with it (along the ray), rather than toward a target the arm cannot
  // reach, so the twist shrinks instead of turning.
  if (any_pinned || approaching) err = -v;
  const JointVector a_toward = pin(steepest(err));
  const JointVector a_prop = pin(proposal);
  const Excess e_sync = excess(a_sync);
  // The tool acceleration and jerk are never made worse than the continuation's own (they
  // may start above the limits when the drift alone exceeds them).
  const double accel_cap = std::max(1.0, e_sync.accel), jerk_cap = std::max(1.0, e_sync.jerk);
  auto rates_ok = [&](const Excess& e) { return e.accel <= accel_cap && e.jerk <= jerk_cap; };
  auto ok = [&](const JointVector& c) {
    const Excess e = excess(c);
    return e.speed <= 1.0 && rates_ok(e);
  };
  auto only_rates_ok = [&](const JointVector& c) { return rates_ok(excess(c)); };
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
    // limits and the tool's acceleration and jerk limits allow, until the invariant holds
    // again. (One step of it barely changes the speed; judged step by step, coasting would
    // look as good.)
    ++counters_.recoveries;
    *a_next = bisect(a_sync, pin(steepest(JointVector(-v))), only_rates_ok);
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
      any_pinned = true;
    }
  }
  if (overridden && excess(*a_next).speed > 1.0) ++counters_.conflicts;
  ++counters_.interventions;
  return kLimitCartesian | (any_pinned ? +kLimitPosition : 0u);
}

}  // namespace gap::controller
