#include "gap/controller/servo_core.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gap::controller {

namespace {

inline double clampd(double x, double lo, double hi) noexcept { return std::min(std::max(x, lo), hi); }

// Fraction of the Cartesian speed limits the targets use (the rest absorbs tracking lag).
constexpr double kCartesianMargin = 0.95;

std::array<double, kMaxJoints> per_joint(const std::vector<double>& v, int n, double fallback) {
  std::array<double, kMaxJoints> out{};
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<size_t>(i);
    out[k] = v.empty() ? fallback : (k < v.size() ? v[k] : v.back());
  }
  return out;
}

ChunkBufferConfig buffer_config(const ServoConfig& c) {
  ChunkBufferConfig b;
  b.max_age_us = static_cast<int64_t>(c.chunk_max_age_ms * 1e3);
  b.future_tolerance_us = static_cast<int64_t>(c.chunk_future_tolerance_ms * 1e3);
  b.ensemble = c.ensemble;
  b.smoothing_us = static_cast<int64_t>(c.smoothing_ms * 1e3);
  b.ensemble_k = c.ensemble_k;
  return b;
}

DiffIkConfig ik_config(const ServoConfig& c) {
  DiffIkConfig k;
  k.damping = c.ik_damping;
  k.singular_threshold = c.ik_singular_threshold;
  k.posture_gain = c.ik_posture_gain;
  k.limit_zone = c.ik_limit_zone;
  return k;
}

const RobotModel& checked(const RobotModel& robot) {
  if (robot.num_joints() < 1 || robot.num_joints() > kMaxJoints)
    throw std::invalid_argument("servo: robot '" + robot.name() + "' has " +
                                std::to_string(robot.num_joints()) + " joints (supported: 1.." +
                                std::to_string(kMaxJoints) + ")");
  return robot;
}

// Feedback velocity u for an error e, limited so that the braking it implies stays within
// `accel` (|u| <= sqrt(2 a |e|)): a large error never asks for a speed it cannot stop from.
inline double shaped(double gain, double e, double accel) noexcept {
  const double lin = gain * e;
  const double cap = std::sqrt(2.0 * accel * std::fabs(e));
  return std::fabs(lin) > cap ? std::copysign(cap, e) : lin;
}

inline Eigen::Vector3d shaped(double gain, const Eigen::Vector3d& e, double accel) noexcept {
  const double n = e.norm();
  if (n < 1e-15) return Eigen::Vector3d::Zero();
  return e * (std::fabs(shaped(gain, n, accel)) / n);
}

// Clamp |v| to vmax; returns true if it clamped.
inline bool clamp_norm(Eigen::Vector3d* v, double vmax) noexcept {
  const double n = v->norm();
  if (n <= vmax) return false;
  *v *= vmax / n;
  return true;
}

}  // namespace

ServoCore::ServoCore(const RobotModel& robot, const ServoConfig& config)
    : n_(checked(robot).num_joints()),
      config_(config),
      estop_mode_(config.estop()),
      command_mode_(config.command()),
      limits_(JointTrajectory::limits_from(robot, config.velocity_scale, config.acceleration_scale)),
      chunks_(robot, limits_, buffer_config(config)),
      ik_(robot, limits_, ik_config(config)),
      cart_guard_(ik_.kinematics(), cartesian_bounds(robot.cartesian(), config.cartesian_scale)) {
  traj_.configure(n_, limits_);
  for (int i = 0; i < n_; ++i) {
    hard_lower_[static_cast<size_t>(i)] = robot.joint(i).limits.lower;
    hard_upper_[static_cast<size_t>(i)] = robot.joint(i).limits.upper;
  }
  kp_ = per_joint(config.impedance_kp, n_, 0.0);
  kd_ = per_joint(config.impedance_kd, n_, 0.0);
  estop_kd_ = per_joint(config.estop_damping_kd, n_, 0.0);
  home_.setZero(n_);
  for (int i = 0; i < n_ && i < static_cast<int>(robot.home().size()); ++i)
    home_[i] = clampd(robot.home()[static_cast<size_t>(i)], limits_[static_cast<size_t>(i)].lower,
                      limits_[static_cast<size_t>(i)].upper);
  const CartesianLimits& c = robot.cartesian();
  v_lin_max_ = c.max_linear_velocity * config.cartesian_scale;
  v_ang_max_ = c.max_angular_velocity * config.cartesian_scale;
  a_lin_max_ = c.max_linear_acceleration * config.cartesian_scale;
  a_ang_max_ = c.max_angular_acceleration * config.cartesian_scale;
  gripper_rate_ = config.gripper_rate > 0.0 ? config.gripper_rate : robot.gripper().max_rate;
  expiry_margin_us_ = static_cast<int64_t>(config.expiry_margin_ms * 1e3);
  source_timeout_us_ = static_cast<int64_t>(config.source_timeout_ms * 1e3);
  lookahead_us_ = static_cast<int64_t>(config.lookahead_ms * 1e3);
  max_gap_us_ = static_cast<int64_t>(config.max_state_gap_ms * 1e3);
  last_q_.setZero(n_);
  last_dq_.setZero(n_);
  dq_target_.setZero(n_);
}

void ServoCore::prepare(gap::arm_command_t* cmd) const {
  const auto n = static_cast<size_t>(n_);
  cmd->num_joints = n_;
  cmd->q.assign(n, 0.0);
  cmd->dq.assign(n, 0.0);
  cmd->tau.assign(n, 0.0);
  cmd->kp.assign(n, 0.0);
  cmd->kd.assign(n, 0.0);
}

bool ServoCore::state_valid(const gap::arm_state_t& s) noexcept {
  const auto n = static_cast<size_t>(n_);
  if (s.num_joints != n_ || s.q.size() != n || s.dq.size() != n) {
    faults_ |= gap::servo_status_t::FAULT_JOINT_MISMATCH;
    return false;
  }
  faults_ &= ~gap::servo_status_t::FAULT_JOINT_MISMATCH;
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(s.q[i]) || !std::isfinite(s.dq[i]) || std::fabs(s.q[i]) > 1e3) return false;
  return true;
}

void ServoCore::resync(const gap::arm_state_t& s) noexcept {
  JointVector q(n_);
  for (int i = 0; i < n_; ++i) q[i] = s.q[static_cast<size_t>(i)];
  traj_.reset(q);
  if (std::isfinite(s.gripper)) gripper_cmd_ = clampd(s.gripper, 0.0, 1.0);
  gripper_ref_ = gripper_cmd_;
  chunks_.clear();
  chunks_.set_started(s.utime);
  chunks_.set_guard(s.utime);
  faults_ &= ~gap::servo_status_t::FAULT_STATE_TIMEOUT;
  initialized_ = true;
  resync_ = false;
  if (!estop_) state_ = gap::servo_status_t::STATE_HOLDING;
}

void ServoCore::engage_estop() noexcept {
  if (estop_) return;
  estop_ = true;
  ++counters_.estops;
  chunks_.clear();
  state_ = gap::servo_status_t::STATE_ESTOP;
  faults_ |= gap::arm_state_t::FAULT_ESTOP;
  if (estop_mode_ == EstopMode::kHold) traj_.freeze();
  estop_damping_ = estop_mode_ == EstopMode::kDamping;
  rt_log(LogLevel::kWarn, "servo: e-stop engaged");
}

void ServoCore::on_estop(const gap::estop_t& msg) noexcept {
  if (msg.engage) {
    engage_estop();
    return;
  }
  if (!estop_) return;
  estop_ = false;
  faults_ &= ~gap::arm_state_t::FAULT_ESTOP;
  // Only chunks computed after the release count; damping let the arm move: re-sync.
  chunks_.clear();
  if (now_us_ != INT64_MIN) chunks_.set_guard(now_us_);
  if (estop_damping_) resync_ = true;
  estop_damping_ = false;
  state_ = traj_.at_rest() ? +gap::servo_status_t::STATE_HOLDING
                           : +gap::servo_status_t::STATE_DECELERATING;
  if (!initialized_) state_ = gap::servo_status_t::STATE_WAITING;
  rt_log(LogLevel::kInfo, "servo: e-stop released");
}

void ServoCore::on_state_timeout() noexcept {
  ++counters_.state_timeouts;
  faults_ |= gap::servo_status_t::FAULT_STATE_TIMEOUT;
  if (!estop_) state_ = gap::servo_status_t::STATE_FAULT;
  chunks_.clear();
  resync_ = true;
}

ChunkResult ServoCore::on_chunk(const gap::action_chunk_t& chunk, int64_t wall_us) noexcept {
  if (estop_) {
    // Validate for the counters, but an engaged e-stop never takes a chunk.
    const ChunkResult r = chunks_.offer(chunk, now_us_ == INT64_MIN ? 0 : now_us_);
    chunks_.clear();
    return r;
  }
  const ChunkResult r = chunks_.offer(chunk, now_us_ == INT64_MIN ? 0 : now_us_);
  if (r == ChunkResult::kAccepted) {
    last_chunk_us_ = now_us_;
    last_chunk_wall_us_ = wall_us;
  }
  return r;
}

Anchor ServoCore::make_anchor() const noexcept {
  Anchor a;
  // While tracking, a new chunk's curve continues the current reference (position and
  // velocity): the reference stays C1 across seams and independent of how well the command
  // follows it. Anchoring on the command instead feeds its tracking error back into every
  // new reference, which limit-cycles in closed loop. Otherwise start from the command.
  ReferenceSample ref;
  if (state_ == gap::servo_status_t::STATE_TRACKING && chunks_.sample(now_us_ + lookahead_us_, &ref)) {
    a.position = ref.position;
    a.rotation = ref.rotation;
    a.linear_velocity = ref.linear_velocity;
    a.angular_velocity = ref.angular_velocity;
    a.q = ref.q;
    a.dq = ref.dq;
    a.gripper = ref.gripper;
    if (ref.kind == chunks_.pending_kind()) return a;
  }
  Jacobian jac;
  Eigen::Isometry3d tip;
  ik_.jacobian(traj_.position(), &jac, &tip);
  const Twist tw = jac * traj_.velocity();
  a.position = tip.translation();
  a.rotation = tip.linear();
  a.linear_velocity = tw.head<3>();
  a.angular_velocity = tw.tail<3>();
  a.q = traj_.position();
  a.dq = traj_.velocity();
  a.gripper = gripper_cmd_;
  return a;
}

uint32_t ServoCore::track_ee(const ReferenceSample& ref, double dt, JointVector* dq_des) noexcept {
  uint32_t flags = 0;
  Jacobian jac;
  Eigen::Isometry3d tip;
  const JointVector& q = traj_.position();
  ik_.jacobian(q, &jac, &tip);
  const Twist e = pose_error(ref.position, ref.rotation, tip.translation(), tip.linear());
  Eigen::Vector3d v = ref.linear_velocity + shaped(config_.ik_position_gain, Eigen::Vector3d(e.head<3>()), 0.5 * a_lin_max_);
  Eigen::Vector3d w = ref.angular_velocity + shaped(config_.ik_orientation_gain, Eigen::Vector3d(e.tail<3>()), 0.5 * a_ang_max_);
  // Plan slightly inside the Cartesian limits (kCartesianMargin): the joints follow the
  // target with a lag, and CartesianGuard enforces the limits on the command itself.
  if (clamp_norm(&v, v_lin_max_ * kCartesianMargin)) flags |= kLimitVelocity;
  if (clamp_norm(&w, v_ang_max_ * kCartesianMargin)) flags |= kLimitVelocity;
  // Cartesian acceleration: the desired twist is a state of its own that moves at most
  // a_max dt per tick. (Rate-limiting against the command's actual twist instead would
  // leave the jerk-limited joint trajectory no headroom and starve it.)
  Eigen::Vector3d dv = v - twist_.head<3>(), dw = w - twist_.tail<3>();
  if (clamp_norm(&dv, a_lin_max_ * dt)) flags |= kLimitAcceleration;
  if (clamp_norm(&dw, a_ang_max_ * dt)) flags |= kLimitAcceleration;
  twist_.head<3>() += dv;
  twist_.tail<3>() += dw;
  const Twist tw = twist_;
  const DiffIkResult r = ik_.solve(q, jac, tw, home_, dq_des);
  ik_residual_ = r.residual;
  return flags;
}

uint32_t ServoCore::track_joint(const ReferenceSample& ref, JointVector* dq_des) const noexcept {
  dq_des->resize(n_);
  const JointVector& q = traj_.position();
  for (int i = 0; i < n_; ++i) {
    const AxisLimits& l = limits_[static_cast<size_t>(i)];
    (*dq_des)[i] = ref.dq[i] + shaped(config_.joint_gain, ref.q[i] - q[i], 0.5 * l.acceleration);
  }
  return 0;
}

void ServoCore::write_fallback(gap::arm_command_t* cmd) const noexcept {
  const auto n = static_cast<size_t>(n_);
  if (cmd->q.size() < n || cmd->dq.size() < n || cmd->tau.size() < n || cmd->kp.size() < n ||
      cmd->kd.size() < n)
    return;  // not prepared: nothing safe to write without allocating
  cmd->num_joints = n_;
  for (size_t i = 0; i < n; ++i) {
    cmd->q[i] = have_command_ ? last_q_[static_cast<int>(i)] : 0.0;
    cmd->dq[i] = have_command_ ? last_dq_[static_cast<int>(i)] : 0.0;
    cmd->tau[i] = 0.0;
    cmd->kp[i] = 0.0;
    cmd->kd[i] = have_command_ ? 0.0 : estop_kd_[i];
  }
  cmd->mode = have_command_ ? +gap::arm_command_t::MODE_POSITION : +gap::arm_command_t::MODE_DAMPING;
  if (have_command_ && command_mode_ == CommandMode::kImpedance) {
    cmd->mode = gap::arm_command_t::MODE_IMPEDANCE;
    for (size_t i = 0; i < n; ++i) {
      cmd->kp[i] = kp_[i];
      cmd->kd[i] = kd_[i];
    }
  }
  cmd->gripper = gripper_cmd_;
}

void ServoCore::write_command(gap::arm_command_t* cmd, const gap::arm_state_t* state) noexcept {
  const auto n = static_cast<size_t>(n_);
  if (cmd->q.size() < n || cmd->dq.size() < n || cmd->tau.size() < n || cmd->kp.size() < n ||
      cmd->kd.size() < n)
    return;
  cmd->num_joints = n_;
  const JointVector& q = traj_.position();
  const JointVector& v = traj_.velocity();
  bool corrected = false;
  for (size_t i = 0; i < n; ++i) {
    const int k = static_cast<int>(i);
    const AxisLimits& l = limits_[i];
    double qi = q[k], vi = v[k];
    // Final check, independent of how the trajectory was made: finite, inside the URDF
    // limits, within the velocity limit. Never expected to act.
    if (!std::isfinite(qi) || !std::isfinite(vi)) {
      qi = have_command_ ? last_q_[k] : clampd(0.0, hard_lower_[i], hard_upper_[i]);
      vi = 0.0;
      corrected = true;
    }
    if (qi < hard_lower_[i] || qi > hard_upper_[i]) {
      qi = clampd(qi, hard_lower_[i], hard_upper_[i]);
      corrected = true;
    }
    if (std::fabs(vi) > l.velocity * (1.0 + 1e-9)) {
      vi = std::copysign(l.velocity, vi);
      corrected = true;
    }
    cmd->q[i] = qi;
    cmd->dq[i] = vi;
    cmd->tau[i] = 0.0;
    cmd->kp[i] = 0.0;
    cmd->kd[i] = 0.0;
    last_q_[k] = qi;
    last_dq_[k] = vi;
  }
  if (corrected) ++counters_.guard_interventions;
  have_command_ = true;
  cmd->mode = gap::arm_command_t::MODE_POSITION;
  if (command_mode_ == CommandMode::kImpedance) {
    cmd->mode = gap::arm_command_t::MODE_IMPEDANCE;
    for (size_t i = 0; i < n; ++i) {
      cmd->kp[i] = kp_[i];
      cmd->kd[i] = kd_[i];
    }
  }
  if (estop_ && estop_damping_) {
    cmd->mode = gap::arm_command_t::MODE_DAMPING;
    for (size_t i = 0; i < n; ++i) {
      if (state != nullptr) cmd->q[i] = clampd(state->q[i], hard_lower_[i], hard_upper_[i]);
      cmd->dq[i] = 0.0;
      cmd->kp[i] = 0.0;
      cmd->kd[i] = estop_kd_[i];
    }
  }
  cmd->gripper = clampd(gripper_cmd_, 0.0, 1.0);
}

void ServoCore::tick(const gap::arm_state_t& state, gap::arm_command_t* cmd, int64_t wall_us) noexcept {
  ++counters_.ticks;
  cmd->utime = state.utime;
  cmd->state_seq = state.seq;
  if (!state_valid(state)) {
    ++counters_.states_rejected;
    if (!initialized_) state_ = gap::servo_status_t::STATE_WAITING;
    if (faults_ & gap::servo_status_t::FAULT_JOINT_MISMATCH) {
      state_ = gap::servo_status_t::STATE_FAULT;
      resync_ = true;  // whatever moved meanwhile, start again from the measurement
    }
    uint64_t hidden = 0;
    if (log_limit_.allow(state.utime, &hidden))
      rt_log(LogLevel::kWarn, "servo: invalid ARM_STATE (num_joints %d for %d joints, or non-finite q/dq; %llu more hidden)",
             state.num_joints, n_, static_cast<unsigned long long>(hidden));
    write_fallback(cmd);
    return;
  }
  const int32_t prev_hw = hw_faults_;
  hw_faults_ = state.fault_flags & 0xffff;
  if ((hw_faults_ & gap::arm_state_t::FAULT_ESTOP) && !(prev_hw & gap::arm_state_t::FAULT_ESTOP))
    engage_estop();

  if (!initialized_ || resync_) {
    resync(state);
    now_us_ = state.utime;
    write_command(cmd, &state);
    return;
  }
  const int64_t dt_us = state.utime - now_us_;
  if (dt_us <= 0) {  // repeated or backwards stamp: answer, do not advance
    ++counters_.states_stale;
    write_command(cmd, &state);
    return;
  }
  if (dt_us > max_gap_us_) {  // state was missing: do not integrate over the gap
    ++counters_.state_gaps;
    resync(state);
    now_us_ = state.utime;
    write_command(cmd, &state);
    return;
  }
  now_us_ = state.utime;
  const double dt = static_cast<double>(dt_us) * 1e-6;

  if (!estop_) {
    if (chunks_.has_pending()) {
      const Anchor anchor = make_anchor();
      if (chunks_.activate_pending(now_us_, anchor)) {
        // Entering tracking: the desired twist starts from what the command does now.
        if (state_ != gap::servo_status_t::STATE_TRACKING) {
          twist_.head<3>() = anchor.linear_velocity;
          twist_.tail<3>() = anchor.angular_velocity;
        }
        state_ = gap::servo_status_t::STATE_TRACKING;
      }
    }
    // A chunk runs up to a second ahead; a dead policy must not keep the arm on it that long.
    const bool tracking = state_ == gap::servo_status_t::STATE_TRACKING;
    // Silent on ARM_STATE time and, when the servo runs live, on the wall clock too: a sim
    // faster than real time must not stop the arm for a source that is on time in wall time.
    const bool wall_silent = wall_us == kNoWallClock || last_chunk_wall_us_ == kNoWallClock ||
                             wall_us - last_chunk_wall_us_ > source_timeout_us_;
    const bool source_gone = tracking && source_timeout_us_ > 0 && last_chunk_us_ != INT64_MIN &&
                             now_us_ - last_chunk_us_ > source_timeout_us_ && wall_silent;
    if (tracking && (source_gone || !chunks_.covers(now_us_ + expiry_margin_us_))) {
      if (source_gone) ++counters_.source_timeouts;
      chunks_.clear();
      chunks_.set_guard(now_us_);
      ++counters_.expiries;
      state_ = gap::servo_status_t::STATE_DECELERATING;
    }
  }

  JointVector dq_des = JointVector::Zero(n_);
  uint32_t flags = 0;
  bool step = true;
  if (estop_) {
    step = estop_mode_ == EstopMode::kBrake;
    if (estop_damping_) {  // keep the trajectory on the measured joints for the release
      JointVector q(n_);
      for (int i = 0; i < n_; ++i) q[i] = state.q[static_cast<size_t>(i)];
      traj_.reset(q);
    }
  } else if (state_ == gap::servo_status_t::STATE_TRACKING) {
    ReferenceSample ref;
    if (chunks_.sample(now_us_ + lookahead_us_, &ref)) {
      flags |= ref.kind == gap::action_chunk_t::KIND_JOINT ? track_joint(ref, &dq_des)
                                                             : track_ee(ref, dt, &dq_des);
      gripper_ref_ = ref.gripper;
    }
  }
  if (step) {
    // Scale the whole joint velocity down to the tightest joint limit and to the Cartesian
    // speed limits (also for joint-space chunks): the tool keeps its direction instead of
    // bending off the path when one limit binds.
    double scale = 1.0;
    for (int i = 0; i < n_; ++i) {
      if (!std::isfinite(dq_des[i])) dq_des[i] = 0.0;
      const double lim = traj_.limits(i).velocity;
      if (std::fabs(dq_des[i]) > lim) scale = std::min(scale, lim / std::fabs(dq_des[i]));
    }
    if (state_ == gap::servo_status_t::STATE_TRACKING) {
      Jacobian jac;
      ik_.jacobian(traj_.position(), &jac, nullptr);
      const Twist tw = jac * dq_des;
      const double lin = tw.head<3>().norm(), ang = tw.tail<3>().norm();
      const double lin_max = v_lin_max_ * kCartesianMargin;
      const double ang_max = v_ang_max_ * kCartesianMargin;
      if (lin > lin_max) scale = std::min(scale, lin_max / lin);
      if (ang > ang_max) scale = std::min(scale, ang_max / ang);
    }
    if (scale < 1.0) {
      dq_des *= scale;
      flags |= kLimitVelocity;
    }
    // The per-joint step, unless the joints' tool contributions would add up beyond the
    // Cartesian limits on the way (CartesianGuard replaces it by an admissible one).
    JointVector a_next;
    flags |= traj_.propose(dq_des, dt, &a_next);
    JointVector a_safe;
    flags |= cart_guard_.filter(traj_, dq_des, a_next, dt, &a_safe);
    traj_.advance(a_safe, dt);
    dq_target_ = dq_des;
  }
  if (state_ == gap::servo_status_t::STATE_DECELERATING && traj_.at_rest())
    state_ = gap::servo_status_t::STATE_HOLDING;
  if (state_ == gap::servo_status_t::STATE_TRACKING) {
    const double dg = clampd(gripper_ref_ - gripper_cmd_, -gripper_rate_ * dt, gripper_rate_ * dt);
    gripper_cmd_ = clampd(gripper_cmd_ + dg, 0.0, 1.0);
  }
  if (flags != 0) ++counters_.commands_clamped;
  if (flags & kLimitCartesian) ++counters_.cartesian_limited;
  if (flags & kLimitPosition) ++counters_.position_brakes;
  limit_flags_ = flags;

  // Tracking error: commanded tool pose vs the measured one.
  const Eigen::Isometry3d cmd_tip = ik_.kinematics().forward(traj_.position());
  Eigen::Vector3d p_meas(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
  Eigen::Quaterniond q_meas = quat_from_wxyz(state.ee_orientation);
  if (!p_meas.allFinite() || !q_meas.coeffs().allFinite() || q_meas.norm() < 0.5) {
    JointVector qm(n_);
    for (int i = 0; i < n_; ++i) qm[i] = state.q[static_cast<size_t>(i)];
    const Eigen::Isometry3d t = ik_.kinematics().forward(qm);
    p_meas = t.translation();
    q_meas = Eigen::Quaterniond(t.linear());
  }
  track_err_m_ = (cmd_tip.translation() - p_meas).norm();
  track_err_rad_ = rotation_log(cmd_tip.linear() * q_meas.normalized().toRotationMatrix().transpose()).norm();

  write_command(cmd, &state);
}

void ServoCore::fill_status(gap::servo_status_t* s) const noexcept {
  s->state = state_;
  s->fault_flags = fault_flags();
  s->ticks = static_cast<int64_t>(counters_.ticks);
  s->state_timeouts = static_cast<int64_t>(counters_.state_timeouts);
  const ChunkCounters& c = chunks_.counters();
  s->chunks_received = static_cast<int64_t>(c.received);
  s->chunks_rejected = static_cast<int64_t>(c.rejected);
  s->chunks_dropped = static_cast<int64_t>(c.dropped);
  s->steps_dropped = static_cast<int64_t>(c.steps_dropped);
  s->commands_clamped = static_cast<int64_t>(counters_.commands_clamped + counters_.guard_interventions);
  s->cartesian_limited = static_cast<int64_t>(counters_.cartesian_limited);
  s->position_brakes = static_cast<int64_t>(counters_.position_brakes);
  s->tracking_error_m = track_err_m_;
  s->tracking_error_rad = track_err_rad_;
  s->ik_residual = ik_residual_;
}

}  // namespace gap::controller
