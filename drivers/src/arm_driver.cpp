#include "gap/drivers/arm_driver.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"

namespace gap::drivers {

namespace {

constexpr double kTiny = 1e-12;

double clampd(double x, double lo, double hi) noexcept { return x < lo ? lo : (x > hi ? hi : x); }

/// Clamp and note whether anything changed.
double clamp_note(double x, double lo, double hi, bool* changed) noexcept {
  const double y = clampd(x, lo, hi);
  if (std::fabs(y - x) > kTiny) *changed = true;
  return y;
}

bool finite_all(const std::vector<double>& v, int n) noexcept {
  if (static_cast<int>(v.size()) < n) return false;
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(v[static_cast<size_t>(i)])) return false;
  return true;
}

}  // namespace

const char* to_string(DriverState s) noexcept {
  switch (s) {
    case DriverState::kDisabled: return "disabled";
    case DriverState::kEnabling: return "enabling";
    case DriverState::kEnabled: return "enabled";
    case DriverState::kDamping: return "damping";
    case DriverState::kFault: return "fault";
  }
  return "?";
}

void apply_robot_limits(const RobotModel& model, DriverSettings* settings) {
  if (static_cast<int>(settings->joints.size()) != model.num_joints())
    throw std::invalid_argument("driver has " + std::to_string(settings->joints.size()) +
                                " joints, robot description '" + model.name() + "' has " +
                                std::to_string(model.num_joints()));
  for (int i = 0; i < model.num_joints(); ++i) {
    const JointLimits& l = model.joint(i).limits;
    JointSettings& j = settings->joints[static_cast<size_t>(i)];
    j.lower = l.lower;
    j.upper = l.upper;
    j.velocity = l.velocity;
    j.effort = std::min(j.effort > 0.0 ? j.effort : l.effort, l.effort);
  }
}

ArmDriver::ArmDriver(const RobotModel& model, DriverSettings settings,
                     std::unique_ptr<Backend> backend)
    : s_(std::move(settings)), backend_(std::move(backend)), kin_(model) {
  nj_ = model.num_joints();
  if (backend_ == nullptr) throw std::invalid_argument("ArmDriver: no backend");
  if (static_cast<int>(s_.joints.size()) != nj_)
    throw std::invalid_argument("ArmDriver: settings have " + std::to_string(s_.joints.size()) +
                                " joints, the robot has " + std::to_string(nj_));
  na_ = nj_ + (s_.has_gripper ? 1 : 0);
  if (backend_->num_actuators() != na_)
    throw std::invalid_argument("ArmDriver: backend has " +
                                std::to_string(backend_->num_actuators()) + " actuators, need " +
                                std::to_string(na_));
  if (na_ > kMaxActuators) throw std::invalid_argument("ArmDriver: too many actuators");
  if (!(s_.rate_hz > 0.0)) throw std::invalid_argument("ArmDriver: rate_hz must be > 0");
  if (s_.gravity_compensation) {
    dyn_ = std::make_unique<Dynamics>(model, Eigen::Vector3d(s_.gravity[0], s_.gravity[1], s_.gravity[2]));
    if (!dyn_->has_inertia())
      throw std::invalid_argument("ArmDriver: gravity compensation, but robot description '" + model.name() +
                                  "' has no inertials");
    dyn_->set_payload(s_.payload_mass, Eigen::Vector3d(s_.payload_com[0], s_.payload_com[1], s_.payload_com[2]));
  }

  // Size every message array once: the cycle then only overwrites elements.
  state_.num_joints = nj_;
  state_.q.assign(static_cast<size_t>(nj_), 0.0);
  state_.dq.assign(static_cast<size_t>(nj_), 0.0);
  state_.tau.assign(static_cast<size_t>(nj_), 0.0);
  state_.command_seq = -1;
  state_.ee_orientation[0] = 1.0;
  status_.driver = backend_->kind();
  status_.bus = backend_->bus_name();
  status_.num_motors = na_;
  status_.motor_error.assign(static_cast<size_t>(na_), 0);
  status_.motor_missing.assign(static_cast<size_t>(na_), 0);
  status_.motor_temperature.assign(static_cast<size_t>(na_), 0.0);
  temperature_.fill(std::numeric_limits<double>::quiet_NaN());
  // auto_enable = false: read limp (the zero-gain probe) until an explicit enable / recovery.
  requests_.enable = true;
  requests_.probe_only = !s_.auto_enable;
}

ArmDriver::~ArmDriver() = default;

void ArmDriver::set_command(const arm_command_t& c, int64_t receive_us) noexcept {
  const bool ok = c.num_joints == nj_ && c.mode >= arm_command_t::MODE_POSITION &&
                  c.mode <= arm_command_t::MODE_DAMPING && backend_->supports_mode(c.mode) &&
                  finite_all(c.q, nj_) &&
                  finite_all(c.dq, nj_) && finite_all(c.tau, nj_) && finite_all(c.kp, nj_) &&
                  finite_all(c.kd, nj_) && std::isfinite(c.gripper);
  if (!ok) {
    ++commands_rejected_;
    last_command_rejected_ = true;
    return;
  }
  last_command_rejected_ = false;
  command_.have = true;
  command_.mode = c.mode;
  command_.seq = c.seq;
  command_.state_seq = c.state_seq;
  command_.receive_us = receive_us;
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    command_.q[k] = c.q[k];
    command_.dq[k] = c.dq[k];
    command_.tau[k] = c.tau[k];
    command_.kp[k] = c.kp[k];
    command_.kd[k] = c.kd[k];
  }
  command_.gripper = c.gripper;
}

DriverState ArmDriver::reported(Phase p) noexcept {
  switch (p) {
    case Phase::kDisabled: return DriverState::kDisabled;
    case Phase::kProbe:
    case Phase::kRamp: return DriverState::kEnabling;
    case Phase::kRun: return DriverState::kEnabled;
    case Phase::kDamp:
    case Phase::kStopping: return DriverState::kDamping;
    case Phase::kFaultStopping:
    case Phase::kFault: return DriverState::kFault;
  }
  return DriverState::kFault;
}

void ArmDriver::request_enable() noexcept {
  requests_.enable = true;
  requests_.probe_only = false;
}
void ArmDriver::request_recover() noexcept { requests_.recover = true; }

void ArmDriver::set_estop(bool engaged) noexcept {
  if (engaged && !requests_.estop) {
    requests_.estop = true;
    requests_.enable = false;
    rt_log(LogLevel::kWarn, "ESTOP engaged: damping, then power off");
    begin_stop(Phase::kDisabled);
  } else if (!engaged) {
    requests_.estop = false;
  }
}

void ArmDriver::request_stop() noexcept {
  requests_.stop = true;
  requests_.enable = false;
  if (!powered()) return;  // stopped() already
  if (!stopping()) begin_stop(Phase::kDisabled);
}

void ArmDriver::hold_here() noexcept {
  for (int i = 0; i < na_; ++i) hold_q_[static_cast<size_t>(i)] = q_[static_cast<size_t>(i)];
}

// ---- transitions -------------------------------------------------------------------------

void ArmDriver::begin_stop(Phase end) noexcept {
  stop_target_ = end;
  if (!powered()) {
    if (phase_ != Phase::kFault) phase_ = end;
    return;
  }
  if (phase_ == Phase::kProbe) {  // limp anyway (zero gains): switch off right away
    BusReport r;
    backend_->power_off(fb_.data(), &r);
    bus_.absorb(r);
    phase_ = end;
    return;
  }
  if (!stopping()) {
    hold_here();
    phase_start_us_ = now_us_;
    phase_ = end == Phase::kFault ? Phase::kFaultStopping : Phase::kStopping;
  } else if (end == Phase::kFault) {
    phase_ = Phase::kFaultStopping;  // a fault during a safe stop: the damping goes on
  }
}

void ArmDriver::finish_stop() noexcept {
  BusReport r;
  backend_->power_off(fb_.data(), &r);
  bus_.absorb(r);
  phase_ = stop_target_;
  rt_log(LogLevel::kInfo, "power stage off (%s)", to_string(driver_state()));
}

void ArmDriver::enter_fault(int32_t flags) noexcept {
  const bool first = (latched_ & flags) != flags;
  latched_ |= flags;
  if (first) rt_log(LogLevel::kError, "fault 0x%x (latched 0x%x): damping, then power off", flags, latched_);
  if (phase_ == Phase::kFaultStopping) return;
  requests_.enable = false;
  begin_stop(Phase::kFault);
}

void ArmDriver::start_probe() noexcept {
  BusReport r;
  seen_.fill(false);
  backend_->power_on(fb_.data(), &r);
  bus_.absorb(r);
  update_state();  // the power-on replies: positions before the first probe command
  phase_ = Phase::kProbe;
  probe_ = ProbeProgress{};
  phase_start_us_ = now_us_;
  enabled_since_us_ = now_us_;
  rt_log(LogLevel::kInfo, "safe start: reading positions with zero gains");
}

void ArmDriver::start_ramp(int64_t now_us) noexcept {
  hold_here();
  ramp_from_ = sent_gain_;  // never back down to zero stiffness on the way up
  phase_ = Phase::kRamp;
  phase_start_us_ = now_us;
}

void ArmDriver::finish_probe(int64_t now_us) noexcept {
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    if (q_[k] < s_.joints[k].lower || q_[k] > s_.joints[k].upper) {
      rt_log(LogLevel::kError, "refusing to enable: a joint is outside its limits");
      enter_fault(arm_state_t::FAULT_JOINT_LIMIT);
      return;
    }
  }
  start_ramp(now_us);
  ActuatorCommand hold[kMaxActuators];
  for (int i = 0; i < na_; ++i) {
    const auto k = static_cast<size_t>(i);
    hold[i] = ActuatorCommand{};
    hold[i].q = i < nj_ ? s_.joints[k].direction * (hold_q_[k] - s_.joints[k].offset) : hold_q_[k];
  }
  BusReport r;
  backend_->engage(hold, &r);
  bus_.absorb(r);
  rt_log(LogLevel::kInfo, "safe start: positions read, ramping gains over %.2f s", s_.ramp_s);
}

void ArmDriver::expire_commands() noexcept {
  // Commands stopped coming: damping hold, latched until an explicit recovery.
  ++commands_expired_;
  latched_ |= arm_state_t::FAULT_COMMAND_TIMEOUT;
  rt_log(LogLevel::kWarn, "ARM_COMMAND expired (%.0f ms): damping hold until recovery",
         s_.command_expiry_s * 1e3);
  hold_here();
  phase_ = Phase::kDamp;
}

void ArmDriver::recover(int64_t now_us) noexcept {
  const bool had_latched = latched_ != 0;
  BusReport r;
  backend_->clear_errors(&r);
  bus_.absorb(r);
  latched_ = 0;
  last_command_rejected_ = false;
  missing_.fill(0);
  motor_error_.fill(0);
  stall_cycles_.fill(0);
  requests_.probe_only = false;
  if (phase_ == Phase::kProbe) {
    // Already reading with zero gains: the probe goes on to the ramp when it is done.
    rt_log(LogLevel::kInfo, "recovery requested: the safe start goes on");
  } else if ((phase_ == Phase::kRun || phase_ == Phase::kRamp) && !had_latched) {
    // A healthy arm: nothing to recover from. Gains and the command stream stay as they are.
    rt_log(LogLevel::kInfo, "recovery requested with nothing latched: no change");
  } else if (phase_ == Phase::kDamp || phase_ == Phase::kRun || phase_ == Phase::kRamp ||
             phase_ == Phase::kStopping) {
    // Still powered (damping, or an ESTOP's stop released before the power-off): hold here
    // and ramp up from the gains last sent. Commands from before count as stale.
    rt_log(LogLevel::kInfo, "recovery requested: holding here, gains ramp up from %.2f", sent_gain_);
    start_ramp(now_us);
    enabled_since_us_ = now_us;
  } else {  // off (disabled or fault): the safe start from the beginning
    rt_log(LogLevel::kInfo, "recovery requested: safe start");
    phase_ = Phase::kDisabled;
    requests_.enable = true;
  }
}

// ---- commands ----------------------------------------------------------------------------

bool ArmDriver::command_fresh(int64_t now_us) const noexcept {
  if (!command_.have || command_.receive_us < enabled_since_us_) return false;
  const auto expiry_us = static_cast<int64_t>(s_.command_expiry_s * 1e6);
  return now_us - command_.receive_us <= expiry_us;
}

bool ArmDriver::pose_plausible() const noexcept {
  // Read in this power-on and inside the limits: a wrong pose would make a wrong torque.
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    if (!seen_[k] || q_[k] < s_.joints[k].lower || q_[k] > s_.joints[k].upper) return false;
  }
  return true;
}

void ArmDriver::update_gravity() noexcept {
  if (dyn_ == nullptr) return;
  // Not in the limp bring-up probe either: its point is checking zero offsets, which a
  // wrong offset would turn into a wrong torque.
  if (!powered() || (phase_ == Phase::kProbe && (requests_.probe_only || !pose_plausible()))) {
    grav_.fill(0.0);
    return;
  }
  JointVector q(nj_), g;
  for (int i = 0; i < nj_; ++i) q[i] = q_[static_cast<size_t>(i)];
  dyn_->gravity(q, &g);
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    // Beyond the effort limit the arm cannot hold itself anyway; never command more.
    grav_[k] = std::isfinite(g[i]) ? clampd(g[i], -s_.joints[k].effort, s_.joints[k].effort) : 0.0;
  }
}

void ArmDriver::build_commands(int64_t now_us) noexcept {
  update_gravity();
  // Default for every phase: zero gains at the last known position, gravity feed-forward.
  for (int i = 0; i < na_; ++i) {
    const auto k = static_cast<size_t>(i);
    cmd_[k] = ActuatorCommand{};
    cmd_[k].q = q_[k];
    cmd_[k].tau = grav_[k];
  }
  switch (phase_) {
    case Phase::kDisabled:
    case Phase::kFault:
    case Phase::kProbe:
      sent_gain_ = 0.0;
      break;
    case Phase::kRamp:
      ramp_commands(now_us);
      break;
    case Phase::kRun:
      if (!run_commands(now_us)) {
        build_commands(now_us);  // expired or stalled: this cycle's commands of the new phase
        return;
      }
      sent_gain_ = 1.0;
      break;
    case Phase::kDamp:
    case Phase::kStopping:
    case Phase::kFaultStopping:
      damping_commands();
      sent_gain_ = 0.0;
      break;
  }
  to_actuator_frame();
}

double ArmDriver::ramp_gain(int64_t now_us) const noexcept {
  if (!(s_.ramp_s > 0.0)) return 1.0;
  return clampd(ramp_from_ + static_cast<double>(now_us - phase_start_us_) * 1e-6 / s_.ramp_s, 0.0, 1.0);
}

void ArmDriver::ramp_commands(int64_t now_us) noexcept {
  const double alpha = ramp_gain(now_us);
  sent_gain_ = alpha;
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    cmd_[k].q = hold_q_[k];
    cmd_[k].kp = alpha * s_.joints[k].kp;
    cmd_[k].kd = alpha * s_.joints[k].kd;
  }
  if (s_.has_gripper) {
    const auto g = static_cast<size_t>(nj_);
    cmd_[g].q = hold_q_[g];
    cmd_[g].kp = alpha * s_.gripper_kp;
    cmd_[g].kd = alpha * s_.gripper_kd;
  }
}

bool ArmDriver::run_commands(int64_t now_us) noexcept {
  const bool fresh = command_fresh(now_us);
  if (!fresh && command_.have && command_.receive_us >= enabled_since_us_) {
    expire_commands();
    return false;
  }
  bool clamped = false;
  for (int i = 0; i < nj_; ++i) joint_command(static_cast<size_t>(i), fresh, &clamped);
  if (s_.has_gripper) gripper_command(fresh, &clamped);
  if (phase_ != Phase::kRun) return false;  // a stall fault: damping from this cycle on
  if (fresh) command_seq_applied_ = command_.seq;
  if (clamped) {
    ++commands_clamped_;
    cycle_flags_ |= arm_state_t::FAULT_COMMAND_CLAMPED;
  }
  return true;
}

void ArmDriver::joint_command(size_t k, bool fresh, bool* clamped) noexcept {
  const JointSettings& j = s_.joints[k];
  ActuatorCommand& c = cmd_[k];
  const double g = grav_[k];
  if (!fresh) {  // enabled, no command yet: hold where we started
    c.q = hold_q_[k];
    c.kp = j.kp;
    c.kd = j.kd;
    c.tau = g;
    return;
  }
  const double qm = q_[k];
  switch (command_.mode) {
    case arm_command_t::MODE_POSITION:
      c = {command_.q[k], command_.dq[k], j.kp, j.kd, g};
      break;
    case arm_command_t::MODE_VELOCITY:
      c = {qm, command_.dq[k], 0.0, j.kd, g};
      break;
    case arm_command_t::MODE_TORQUE:
      c = {qm, 0.0, 0.0, 0.0, command_.tau[k]};
      break;
    case arm_command_t::MODE_IMPEDANCE:
      c = {command_.q[k], command_.dq[k], clamp_note(command_.kp[k], 0.0, j.max_kp, clamped),
           clamp_note(command_.kd[k], 0.0, j.max_kd, clamped), command_.tau[k]};
      break;
    default:  // MODE_DAMPING
      c = {qm, 0.0, 0.0, command_.kd[k] > 0.0 ? clampd(command_.kd[k], 0.0, j.max_kd) : j.damping_kd, g};
      break;
  }
  // The driver trusts no one: the robot description's limits, again.
  c.q = clamp_note(c.q, j.lower, j.upper, clamped);
  bool far = false;
  c.q = clamp_note(c.q, qm - s_.max_position_error, qm + s_.max_position_error, &far);
  if (far) *clamped = true;
  check_stall(k, far, c);
  c.dq = clamp_note(c.dq, -j.velocity, j.velocity, clamped);
  c.tau = clamp_note(c.tau, -j.effort, j.effort, clamped);
}

void ArmDriver::check_stall(size_t k, bool far, const ActuatorCommand& c) noexcept {
  // A joint that does not follow its target (stuck actuator, blocked joint).
  if (!far || !(c.kp > 0.0)) {
    stall_cycles_[k] = 0;
    return;
  }
  ++stall_cycles_[k];
  const double period_s = 1.0 / s_.rate_hz;
  if (static_cast<double>(stall_cycles_[k]) * period_s >= s_.stall_s) {
    motor_error_[k] = kMotorErrorStall;
    enter_fault(arm_state_t::FAULT_MOTOR);
  }
}

void ArmDriver::gripper_command(bool fresh, bool* clamped) noexcept {
  const auto g = static_cast<size_t>(nj_);
  const double opening = fresh ? clamp_note(command_.gripper, 0.0, 1.0, clamped) : -1.0;
  cmd_[g].q = opening >= 0.0 ? s_.gripper_closed + opening * (s_.gripper_open - s_.gripper_closed) : hold_q_[g];
  cmd_[g].kp = s_.gripper_kp;
  cmd_[g].kd = s_.gripper_kd;
}

void ArmDriver::damping_commands() noexcept {
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    cmd_[k].q = hold_q_[k];
    cmd_[k].kd = s_.joints[k].damping_kd;
  }
  if (s_.has_gripper) cmd_[static_cast<size_t>(nj_)].q = hold_q_[static_cast<size_t>(nj_)];
}

void ArmDriver::to_actuator_frame() noexcept {
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    const double d = s_.joints[k].direction;
    cmd_[k].q = d * (cmd_[k].q - s_.joints[k].offset);
    cmd_[k].dq *= d;
    cmd_[k].tau *= d;
  }
}

// ---- the cycle ---------------------------------------------------------------------------

void ArmDriver::cycle(int64_t now_us) noexcept {
  const int64_t t0 = monotonic_us();
  now_us_ = now_us;
  cycle_flags_ = 0;
  if (window_start_us_ == 0) window_start_us_ = now_us;
  handle_requests(now_us);
  build_commands(now_us);
  exchange();
  advance(now_us);
  publish_state(now_us);
  ++cycles_;
  ++window_cycles_;
  cycle_stats_.add(static_cast<double>(monotonic_us() - t0));
}

void ArmDriver::handle_requests(int64_t now_us) noexcept {
  // In order of precedence: stop / estop, recovery, enable.
  // A recovery asked for during a fault's stop waits until the power stage is off; during
  // an ESTOP's stop it takes over from the damping (still powered, nothing to power-cycle).
  if (requests_.recover && phase_ != Phase::kFaultStopping) {
    requests_.recover = false;
    if (requests_.estop) {
      rt_log(LogLevel::kWarn, "recovery refused: ESTOP still engaged");
    } else if (!requests_.stop) {
      recover(now_us);
    }
  }
  if (requests_.enable && !requests_.estop && !requests_.stop && phase_ == Phase::kDisabled) {
    requests_.enable = false;
    start_probe();
  }
}

void ArmDriver::exchange() noexcept {
  BusReport rep;
  backend_->exchange(cmd_.data(), powered(), fb_.data(), &rep);
  last_wait_us_ = rep.wait_us;
  bus_.absorb(rep);
  update_state();
  if (rep.error_frames > 0) cycle_flags_ |= arm_state_t::FAULT_BUS;
  if (rep.bus_off || rep.io_error) enter_fault(arm_state_t::FAULT_BUS);
}

void ArmDriver::advance(int64_t now_us) noexcept {
  // Phase transitions that depend on this cycle's feedback.
  const double in_phase_s = static_cast<double>(now_us - phase_start_us_) * 1e-6;
  switch (phase_) {
    case Phase::kProbe:
      step_probe(now_us);
      break;
    case Phase::kRamp:
      if (in_phase_s >= s_.ramp_s || ramp_gain(now_us) >= 1.0) {
        phase_ = Phase::kRun;
        rt_log(LogLevel::kInfo, "enabled");
      }
      break;
    case Phase::kStopping:
    case Phase::kFaultStopping:
      if (in_phase_s >= s_.stop_damping_s) finish_stop();
      break;
    default:
      break;
  }
}

void ArmDriver::step_probe(int64_t now_us) noexcept {
  ++probe_.cycles;
  bool all = true;
  for (int i = 0; i < na_; ++i) all = all && fb_[static_cast<size_t>(i)].valid;
  probe_.incomplete = all ? 0 : probe_.incomplete + 1;
  if (all) probe_.answered = true;
  if (requests_.probe_only) {
    // Limp reading for bring-up: a fault only if replies stay away.
    if ((!probe_.answered && probe_.cycles >= s_.probe_timeout_cycles) ||
        (probe_.answered && probe_.incomplete >= s_.missing_limit)) {
      rt_log(LogLevel::kError, "not every actuator answers");
      enter_fault(arm_state_t::FAULT_MISSING_REPLY);
    }
  } else if (all && probe_.cycles >= s_.probe_cycles) {
    finish_probe(now_us);
  } else if (probe_.cycles >= s_.probe_timeout_cycles) {
    rt_log(LogLevel::kError, "refusing to enable: not every actuator answers");
    enter_fault(arm_state_t::FAULT_MISSING_REPLY);
  }
}

void ArmDriver::publish_state(int64_t now_us) noexcept {
  state_.utime = now_us;
  state_.command_seq = command_seq_applied_;
  JointVector qv(nj_);
  for (int i = 0; i < nj_; ++i) {
    const auto k = static_cast<size_t>(i);
    state_.q[k] = q_[k];
    state_.dq[k] = dq_[k];
    state_.tau[k] = tau_[k];
    qv[i] = q_[k];
  }
  const Eigen::Isometry3d tip = kin_.forward(qv);
  const Eigen::Quaterniond rot(tip.rotation());
  for (int a = 0; a < 3; ++a) state_.ee_position[a] = tip.translation()[a];
  quat_to_wxyz(rot, state_.ee_orientation);
  if (s_.has_gripper) {
    const double span = s_.gripper_open - s_.gripper_closed;
    const double g = std::fabs(span) > kTiny ? (q_[static_cast<size_t>(nj_)] - s_.gripper_closed) / span : 0.0;
    state_.gripper = clampd(g, 0.0, 1.0);
  } else {
    state_.gripper = command_.have ? clampd(command_.gripper, 0.0, 1.0) : 0.0;  // no gripper: echo
  }
  state_.fault_flags = fault_flags();
}

int32_t ArmDriver::fault_flags() const noexcept {
  int32_t flags = latched_ | cycle_flags_;
  if (!powered() || phase_ == Phase::kProbe) flags |= arm_state_t::FAULT_DISABLED;
  if (requests_.estop) flags |= arm_state_t::FAULT_ESTOP;
  if (last_command_rejected_) flags |= arm_state_t::FAULT_COMMAND_REJECTED;
  return flags;
}

void ArmDriver::update_state() noexcept {
  bool beyond = false;
  for (int i = 0; i < na_; ++i) {
    const auto k = static_cast<size_t>(i);
    const ActuatorFeedback& f = fb_[k];
    if (f.valid) {
      missing_[k] = 0;
      if (i < nj_) {
        const JointSettings& j = s_.joints[k];
        q_[k] = j.direction * f.q + j.offset;
        dq_[k] = j.direction * f.dq;
        tau_[k] = j.direction * f.tau;
        beyond = beyond || q_[k] < j.lower || q_[k] > j.upper;
      } else {
        q_[k] = f.q;
        dq_[k] = f.dq;
        tau_[k] = f.tau;
      }
      known_[k] = true;
      seen_[k] = true;
      temperature_[k] = f.temperature;
      if (f.error != 0) {
        if (motor_error_[k] != f.error)
          rt_log(LogLevel::kError, "actuator %d reports error 0x%x", i, static_cast<unsigned>(f.error));
        motor_error_[k] = f.error;
        if (powered()) enter_fault(arm_state_t::FAULT_MOTOR);
      }
    } else if (powered()) {
      ++missing_[k];
      ++missing_total_;
      cycle_flags_ |= arm_state_t::FAULT_MISSING_REPLY;
      // The probe has its own timeout; afterwards N in a row is a fault.
      if (phase_ != Phase::kProbe && missing_[k] >= s_.missing_limit &&
          (latched_ & arm_state_t::FAULT_MISSING_REPLY) == 0) {
        rt_log(LogLevel::kError, "actuator %d: %d replies missing in a row", i, missing_[k]);
        enter_fault(arm_state_t::FAULT_MISSING_REPLY);
      }
    }
  }
  if (beyond) cycle_flags_ |= arm_state_t::FAULT_JOINT_LIMIT;
}

driver_status_t& ArmDriver::status(int64_t now_us) noexcept {
  status_.utime = now_us;
  status_.state = static_cast<int8_t>(driver_state());
  status_.fault_flags = state_.fault_flags;
  const double window_s = static_cast<double>(now_us - window_start_us_) * 1e-6;
  status_.cycle_hz = window_s > 0.0 ? static_cast<double>(window_cycles_) / window_s : 0.0;
  status_.cycle_us_mean = cycle_stats_.mean();
  status_.cycle_us_p99 = cycle_stats_.percentile(0.99);
  status_.cycle_us_max = cycle_stats_.max();
  status_.cycles = cycles_;
  status_.tx_frames = bus_.tx_frames;
  status_.rx_frames = bus_.rx_frames;
  status_.missing_replies = missing_total_;
  status_.crc_errors = bus_.crc_errors;
  status_.retries = bus_.retries;
  status_.error_frames = bus_.error_frames;
  status_.commands_clamped = commands_clamped_;
  status_.commands_expired = commands_expired_;
  for (int i = 0; i < na_; ++i) {
    const auto k = static_cast<size_t>(i);
    status_.motor_error[k] = motor_error_[k];
    status_.motor_missing[k] = missing_[k];
    status_.motor_temperature[k] = temperature_[k];
  }
  cycle_stats_.reset();
  window_start_us_ = now_us;
  window_cycles_ = 0;
  return status_;
}

}  // namespace gap::drivers
