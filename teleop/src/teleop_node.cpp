#include "gap/teleop/teleop_node.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "gap/common/channels.hpp"
#include "gap/common/kinematics.hpp"

namespace gap::teleop {
namespace {

int64_t random_session() {
  std::random_device rd;
  return (static_cast<int64_t>(rd()) << 31) ^ static_cast<int64_t>(rd()) ^ gap::wall_us();
}

Eigen::Quaterniond rotate_by(const Eigen::Vector3d& rotvec, const Eigen::Quaterniond& q) {
  const double angle = rotvec.norm();
  if (angle < 1e-12) return q;
  return (Eigen::Quaterniond(Eigen::AngleAxisd(angle, rotvec / angle)) * q).normalized();
}

bool finite_pose(const gap::arm_state_t& s) {
  for (double v : s.ee_position)
    if (!std::isfinite(v)) return false;
  double n = 0;
  for (double v : s.ee_orientation) {
    if (!std::isfinite(v)) return false;
    n += v * v;
  }
  return n > 0.5 && n < 1.5;
}

}  // namespace

TeleopNode::TeleopNode(gap::LcmNode& node, const TeleopConfig& config, InputDevice& device, const gap::Clock* clock)
    : config_(config),
      device_(device),
      clock_(clock != nullptr ? clock : &monotonic_),
      arm_state_clock_(config.clock == "arm_state"),
      state_sub_(node, gap::channels::kArmState, clock_),
      task_sub_(node, gap::channels::kSimTask),
      estop_sub_(node, gap::channels::kEstop),
      chunk_pub_(node, gap::channels::kPolicyAction),
      episode_pub_(node, gap::channels::kEpisode) {
  dt_ = 1.0 / config_.rate_hz;
  period_us_ = static_cast<int64_t>(std::llround(1e6 / config_.rate_hz));
  const size_t h = static_cast<size_t>(config_.horizon);
  chunk_.session = random_session();
  chunk_.source = config_.source;
  chunk_.dt = dt_;
  chunk_.horizon = config_.horizon;
  chunk_.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  chunk_.position.assign(h, std::vector<double>(3, 0.0));
  chunk_.orientation.assign(h, std::vector<double>(4, 0.0));
  chunk_.gripper.assign(h, 1.0);
  chunk_.num_joints = 0;
  chunk_.joint_q.assign(h, std::vector<double>());
  next_episode_ = config_.first_episode;
  episode_.policy = config_.source;
}

int64_t TeleopNode::now_us() const noexcept {
  if (arm_state_clock_) {
    const gap::arm_state_t* s = state_sub_.latest();
    return s != nullptr ? s->utime : 0;
  }
  return clock_->now_us();
}

void TeleopNode::step() noexcept {
  if (state_sub_.latest() == nullptr) return;  // nothing to anchor on or stamp with yet
  const int64_t now = now_us();
  device_.poll(now, &command_);
  handle_requests();
  if (!ticking_) {
    ticking_ = true;
    next_tick_us_ = now;
  }
  if (now >= next_tick_us_) {
    tick(now);
    next_tick_us_ += period_us_;
    if (next_tick_us_ <= now) next_tick_us_ = now + period_us_;  // after a stall: re-anchor, no burst
  }
}

void TeleopNode::handle_requests() noexcept {
  const gap::arm_state_t& state = *state_sub_.latest();
  for (int i = 0; i < command_.num_episode_requests; ++i) {
    const EpisodeRequest r = command_.episode_requests[static_cast<size_t>(i)];
    switch (r) {
      case EpisodeRequest::kStart:
        if (episode_open_) ++counters_.episode_requests_ignored;
        else start_episode(state);
        break;
      case EpisodeRequest::kToggle:
        if (episode_open_) stop_episode(state, true, false);
        else start_episode(state);
        break;
      case EpisodeRequest::kStopSuccess:
      case EpisodeRequest::kStopFailure:
      case EpisodeRequest::kDiscard:
        if (episode_open_) stop_episode(state, r == EpisodeRequest::kStopSuccess, r == EpisodeRequest::kDiscard);
        else if (stopped_) verdict_after_stop(state, r);
        else ++counters_.episode_requests_ignored;
        break;
      case EpisodeRequest::kNone: break;
    }
  }
  command_.num_episode_requests = 0;
  // Applied at the next tick, and only if engaged then: the deadman guards the gripper too.
  if (command_.gripper_request != GripperRequest::kNone) pending_gripper_ = command_.gripper_request;
  command_.gripper_request = GripperRequest::kNone;
}

void TeleopNode::apply_gripper_request() noexcept {
  switch (pending_gripper_) {
    case GripperRequest::kOpen: gripper_target_ = 1.0; break;
    case GripperRequest::kClose: gripper_target_ = 0.0; break;
    case GripperRequest::kToggle: gripper_target_ = gripper_target_ > 0.5 ? 0.0 : 1.0; break;
    case GripperRequest::kNone: break;
  }
  pending_gripper_ = GripperRequest::kNone;
}

void TeleopNode::start_episode(const gap::arm_state_t& state) noexcept {
  episode_.episode = next_episode_++;
  episode_.task = config_.task;
  episode_.placement = config_.placement;
  episode_.perturbation.clear();
  episode_.placement_seed = 0;
  const gap::sim_task_t* sim = task_sub_.latest();
  if (config_.use_sim_task && sim != nullptr) {
    if (config_.task.empty()) episode_.task = sim->task;
    episode_.placement = sim->placement;
    episode_.placement_seed = sim->seed;
  }
  episode_.success = false;
  episode_.duration_s = 0.0;
  episode_.steps = 0;
  episode_start_utime_ = state.utime;
  episode_open_ = true;
  stopped_ = false;
  event_ = gap::episode_event(episode_, gap::episode_t::EVENT_START, state.utime);
  episode_pub_.publish(&event_);
  ++counters_.episodes_started;
}

void TeleopNode::stop_episode(const gap::arm_state_t& state, bool success, bool discard) noexcept {
  episode_.success = success && !discard;
  episode_.duration_s = static_cast<double>(state.utime - episode_start_utime_) * 1e-6;
  event_ = gap::episode_event(episode_, discard ? gap::episode_t::EVENT_DISCARD : gap::episode_t::EVENT_STOP,
                              state.utime);
  event_.duration_s = episode_.duration_s;  // episode_event() fills the outcome on EVENT_STOP only
  event_.steps = static_cast<int32_t>(episode_.steps);
  episode_pub_.publish(&event_);
  episode_open_ = false;
  stopped_ = !discard;
  if (discard) ++counters_.episodes_discarded;
  else if (success) ++counters_.episodes_succeeded;
  else ++counters_.episodes_failed;
}

// The operator's second thought about the episode just stopped, before the next begin: a
// relabel (only when the label changes) or a discard. gap-train dataset applies it to that
// episode (docs/dataset-format.md, "Episodes").
void TeleopNode::verdict_after_stop(const gap::arm_state_t& state, EpisodeRequest request) noexcept {
  const bool discard = request == EpisodeRequest::kDiscard;
  const bool success = request == EpisodeRequest::kStopSuccess;
  if (!discard && success == episode_.success) {
    ++counters_.episode_requests_ignored;
    return;
  }
  event_ = gap::episode_event(episode_, discard ? gap::episode_t::EVENT_DISCARD : gap::episode_t::EVENT_RELABEL,
                              state.utime);
  event_.success = discard ? false : success;
  event_.duration_s = episode_.duration_s;
  event_.steps = static_cast<int32_t>(episode_.steps);
  episode_pub_.publish(&event_);
  if (discard) {
    stopped_ = false;
    ++counters_.episodes_discarded;
  } else {
    episode_.success = success;
    ++counters_.episodes_relabelled;
  }
}

void TeleopNode::velocities(Eigen::Vector3d* v, Eigen::Vector3d* w, double* g) const noexcept {
  const auto& s = config_.axis_scale;
  Eigen::Vector3d lin = command_.linear.cwiseMax(-1.0).cwiseMin(1.0);
  Eigen::Vector3d ang = command_.angular.cwiseMax(-1.0).cwiseMin(1.0);
  if (!lin.allFinite()) lin.setZero();
  if (!ang.allFinite()) ang.setZero();
  for (int i = 0; i < 3; ++i) {
    lin[i] *= s[static_cast<size_t>(i)] * config_.linear_speed;
    ang[i] *= s[static_cast<size_t>(i + 3)] * config_.angular_speed;
  }
  const Eigen::Matrix3d r = target_q_.toRotationMatrix();
  *v = config_.linear_frame == "tool" ? Eigen::Vector3d(r * lin) : lin;
  *w = config_.angular_frame == "tool" ? Eigen::Vector3d(r * ang) : ang;
  const double gv = std::isfinite(command_.gripper_velocity) ? std::clamp(command_.gripper_velocity, -1.0, 1.0) : 0.0;
  *g = gv * config_.gripper_speed;
}

void TeleopNode::advance_target(const gap::arm_state_t& state) noexcept {
  // The previous chunk's first step is where the target is now (chunks are time-consistent).
  target_p_ += last_v_ * dt_;
  target_q_ = rotate_by(last_w_ * dt_, target_q_);
  gripper_target_ = std::clamp(gripper_target_ + last_g_ * dt_, 0.0, 1.0);
  // Never lead the measured tool by more than max_lead: pushing against a limit (the servo's
  // workspace clamp, a joint limit, contact) must not wind up a jump for later.
  const Eigen::Vector3d p(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
  const Eigen::Quaterniond q = gap::quat_from_wxyz(state.ee_orientation).normalized();
  const Eigen::Vector3d d = target_p_ - p;
  if (d.norm() > config_.max_lead_m) target_p_ = p + d * (config_.max_lead_m / d.norm());
  const double angle = q.angularDistance(target_q_);
  if (angle > config_.max_lead_rad) target_q_ = q.slerp(config_.max_lead_rad / angle, target_q_).normalized();
}

void TeleopNode::tick(int64_t now) noexcept {
  ++counters_.ticks;
  const gap::arm_state_t& state = *state_sub_.latest();
  const bool fresh = finite_pose(state) &&
                     (arm_state_clock_ || static_cast<double>(clock_->now_us() - state_sub_.receive_time_us()) <=
                                              config_.state_timeout_ms * 1e3);
  // An e-stopped or disabled arm: stop asking, and start again from the measured tool after
  // the release (the servo accepts only chunks computed after it anyway).
  const gap::estop_t* estop = estop_sub_.latest();
  const bool arm_ready = (state.fault_flags & (gap::arm_state_t::FAULT_ESTOP | gap::arm_state_t::FAULT_DISABLED)) == 0 &&
                         (estop == nullptr || !estop->engage);
  const int64_t timeout_us = static_cast<int64_t>(config_.deadman_timeout_s * 1e6);
  const bool recent = command_.last_event_us != std::numeric_limits<int64_t>::min() &&
                      now - command_.last_event_us <= timeout_us;
  const bool held = command_.deadman_is_button && config_.held_button_is_input;
  const bool deadman = command_.device_ok && command_.deadman && !command_.quit;
  const bool active = deadman && (held || recent);
  // Joint targets (a leader arm): the follower's joint count, and at engagement every joint
  // already close to its target (the servo would otherwise sweep the arm over at full speed).
  const int n = command_.num_joints;
  bool joints_ok = true;
  if (n > 0 && active && fresh && arm_ready) {
    if (state.num_joints != n || state.q.size() != static_cast<size_t>(n)) {
      joints_ok = false;
      ++counters_.joint_mismatch;
    } else if (!engaged_) {
      for (int j = 0; j < n; ++j)
        if (!(std::fabs(command_.joint_q[static_cast<size_t>(j)] - state.q[static_cast<size_t>(j)]) <=
              config_.joint_sync_tolerance_rad))
          joints_ok = false;
      if (!joints_ok) ++counters_.out_of_sync;
    }
  }
  if (!active || !fresh || !arm_ready || !joints_ok) {
    pending_gripper_ = GripperRequest::kNone;
    if (active && !fresh) ++counters_.stale_state;
    if (active && fresh && !arm_ready) ++counters_.arm_stopped;
    if (engaged_) {
      if (!deadman) ++counters_.deadman_releases;
      else if (!active) ++counters_.deadman_timeouts;
      engaged_ = false;
      if (config_.stop_chunk && fresh && arm_ready) {
        advance_target(state);
        last_v_.setZero();
        last_w_.setZero();
        last_g_ = 0.0;
        publish_chunk(state);
        ++counters_.stop_chunks;
      }
    }
    return;
  }
  if (!engaged_) {  // start from where the tool is
    engaged_ = true;
    ++counters_.engagements;
    target_p_ = Eigen::Vector3d(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
    target_q_ = gap::quat_from_wxyz(state.ee_orientation).normalized();
    if (!gripper_known_) {
      gripper_target_ = std::isfinite(state.gripper) ? std::clamp(state.gripper, 0.0, 1.0) : 1.0;
      gripper_known_ = true;
    }
    last_v_.setZero();
    last_w_.setZero();
    last_g_ = 0.0;
  } else {
    advance_target(state);
  }
  apply_gripper_request();
  if (n > 0) {  // hold the leader's pose over the chunk
    last_v_.setZero();
    last_w_.setZero();
    last_g_ = 0.0;
    num_joint_targets_ = n;
    for (int j = 0; j < n; ++j) joint_target_[static_cast<size_t>(j)] = command_.joint_q[static_cast<size_t>(j)];
    if (command_.gripper_opening >= 0.0) gripper_target_ = std::clamp(command_.gripper_opening, 0.0, 1.0);
    target_p_ = Eigen::Vector3d(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
    target_q_ = gap::quat_from_wxyz(state.ee_orientation).normalized();
  } else {
    num_joint_targets_ = 0;
    velocities(&last_v_, &last_w_, &last_g_);
  }
  publish_chunk(state);
}

void TeleopNode::publish_chunk(const gap::arm_state_t& state) noexcept {
  chunk_.obs_utime = state.utime;
  // Publication time on the arm's clock: the state's stamp plus how long ago it arrived.
  chunk_.utime = state.utime + (arm_state_clock_ ? 0 : std::max<int64_t>(0, clock_->now_us() - state_sub_.receive_time_us()));
  for (size_t i = 0; i < chunk_.position.size(); ++i) {
    const double t = static_cast<double>(i + 1) * dt_;
    const Eigen::Vector3d p = target_p_ + last_v_ * t;
    const Eigen::Quaterniond q = rotate_by(last_w_ * t, target_q_);
    auto& pos = chunk_.position[i];
    pos[0] = p.x();
    pos[1] = p.y();
    pos[2] = p.z();
    auto& o = chunk_.orientation[i];
    o[0] = q.w();
    o[1] = q.x();
    o[2] = q.y();
    o[3] = q.z();
    chunk_.gripper[i] = std::clamp(gripper_target_ + last_g_ * t, 0.0, 1.0);
  }
  // KIND_JOINT for joint targets (the tool pose above is then only a valid filler: the
  // measured one); the vectors are sized once, at the first joint chunk.
  const size_t nj = static_cast<size_t>(num_joint_targets_);
  chunk_.kind = nj > 0 ? gap::action_chunk_t::KIND_JOINT : gap::action_chunk_t::KIND_EE_ABSOLUTE;
  chunk_.num_joints = num_joint_targets_;
  for (auto& row : chunk_.joint_q) {
    row.resize(nj);
    for (size_t j = 0; j < nj; ++j) row[j] = joint_target_[j];
  }
  chunk_pub_.publish(&chunk_);
  ++counters_.chunks;
  if (episode_open_) ++episode_.steps;
}

void TeleopNode::shutdown() noexcept {
  const gap::arm_state_t* state = state_sub_.latest();
  if (state == nullptr) return;
  if (engaged_) {
    engaged_ = false;
    ++counters_.deadman_releases;
    if (config_.stop_chunk && finite_pose(*state)) {
      advance_target(*state);
      last_v_.setZero();
      last_w_.setZero();
      last_g_ = 0.0;
      publish_chunk(*state);
      ++counters_.stop_chunks;
    }
  }
  if (episode_open_) stop_episode(*state, false, true);
}

}  // namespace gap::teleop
