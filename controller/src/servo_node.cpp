#include "gap/controller/servo_node.hpp"

#include <time.h>

#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"

namespace gap::controller {

namespace {
inline int64_t mono_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}
}  // namespace

ServoNode::ServoNode(gap::LcmNode& node, const gap::RobotModel& robot, const ServoConfig& config)
    : node_(node),
      config_(config),
      core_(std::make_unique<ServoCore>(robot, config)),
      state_sub_(node, gap::channels::kArmState),
      chunk_sub_(node, gap::channels::kPolicyAction),
      estop_sub_(node, gap::channels::kEstop),
      cmd_pub_(node, gap::channels::kArmCommand),
      status_pub_(node, gap::channels::kServoStatus) {
  core_->prepare(&cmd_);
  watchdog_us_ = static_cast<int64_t>(config.watchdog_ms * 1e3);
  status_period_us_ = static_cast<int64_t>(config.status_period_ms * 1e3);
  core_->fill_status(&status_);
  // Everything happens in the callbacks; take() marks each message read so that the
  // subscriptions' own drop counters stay meaningful.
  state_sub_.on_message([this](const gap::arm_state_t& m) {
    state_sub_.take();
    on_state(m);
  });
  chunk_sub_.on_message([this](const gap::action_chunk_t& m) {
    chunk_sub_.take();
    on_chunk(m);
  });
  estop_sub_.on_message([this](const gap::estop_t& m) {
    estop_sub_.take();
    on_estop(m);
  });
}

ServoNode::~ServoNode() = default;

void ServoNode::on_state(const gap::arm_state_t& msg) noexcept {
  const int64_t t0 = mono_ns();
  const int64_t arrival_us = t0 / 1000;
  if (guard_stalls_ && !admit_after_stall(msg, arrival_us)) return;
  tick(msg, t0);
}

bool ServoNode::admit_after_stall(const gap::arm_state_t& msg, int64_t arrival_us) noexcept {
  if (!draining_) {
    if (have_state_ && !timed_out_ && arrival_us - last_arrival_us_ > watchdog_us_) {
      ++stalls_;
      timed_out_ = true;
      core_->on_state_timeout();
      rt_log(LogLevel::kWarn, "servo: stalled for %lld ms with ARM_STATE queued: fault, skipping the backlog",
             static_cast<long long>((arrival_us - last_arrival_us_) / 1000));
    }
    if (!timed_out_) return true;
    // After a stall, or a watchdog timeout that poll() saw first (the servo stopped between
    // two polls), what queued meanwhile is old, and LCM's receive thread may still be
    // handing it over: answer nothing until states arrive live again.
    draining_ = true;
    live_pairs_ = 0;
    drain_start_us_ = arrival_us;
  } else {
    // A backlog arrives microseconds apart while its stamps advance a period each; live
    // states arrive about as far apart as their stamps are.
    const int64_t d_arrival = arrival_us - drain_prev_arrival_us_;
    const int64_t d_stamp = msg.utime - drain_prev_utime_;
    live_pairs_ = (d_stamp > 0 && 2 * d_arrival >= d_stamp) ? live_pairs_ + 1 : 0;
  }
  drain_prev_arrival_us_ = arrival_us;
  drain_prev_utime_ = msg.utime;
  last_arrival_us_ = arrival_us;
  if (live_pairs_ < kLivePairs && arrival_us - drain_start_us_ < kMaxDrainUs) return false;
  // Live again (or draining for too long to be a backlog): the core re-syncs on this state.
  draining_ = false;
  return true;
}

void ServoNode::tick(const gap::arm_state_t& msg, int64_t t0_ns) noexcept {
  const int64_t arrival_us = t0_ns / 1000;
  if (have_state_ && !timed_out_) period_stats_.add(static_cast<double>(arrival_us - last_arrival_us_));
  last_arrival_us_ = arrival_us;
  have_state_ = true;
  timed_out_ = false;
  last_state_utime_ = msg.utime;

  core_->tick(msg, &cmd_, wall_clock_ ? arrival_us : ServoCore::kNoWallClock);
  cmd_pub_.publish(&cmd_);

  const double compute_us = static_cast<double>(mono_ns() - t0_ns) * 1e-3;
  compute_stats_.add(compute_us);
  if (compute_us > config_.tick_budget_us) ++overruns_;
  if (last_status_utime_ == INT64_MIN || msg.utime - last_status_utime_ >= status_period_us_ ||
      msg.utime < last_status_utime_)
    publish_status(msg.utime);
}

void ServoNode::on_chunk(const gap::action_chunk_t& msg) noexcept {
  const ChunkResult r = core_->on_chunk(msg, wall_clock_ ? monotonic_us() : ServoCore::kNoWallClock);
  if (r != ChunkResult::kAccepted) {
    // Rejections are normal at start-up (start guard); say so at debug level only.
    rt_log(LogLevel::kDebug, "servo: chunk seq %lld rejected: %s", static_cast<long long>(msg.seq),
           to_string(r));
  }
}

void ServoNode::on_estop(const gap::estop_t& msg) noexcept { core_->on_estop(msg); }

void ServoNode::publish_status(int64_t utime) noexcept {
  core_->fill_status(&status_);
  status_.utime = utime;
  status_.compute_us_mean = compute_stats_.mean();
  status_.compute_us_p99 = compute_stats_.percentile(0.99);
  status_.compute_us_max = compute_stats_.max();
  status_.period_us_mean = period_stats_.mean();
  status_.period_us_p99 = period_stats_.percentile(0.99);
  status_.period_us_max = period_stats_.max();
  status_.overruns = overruns_;
  // Undecodable chunks and, with authentication on, chunks without a valid MAC (docs/auth.md)
  // count as rejected; LCM-side keep-latest replacements as dropped.
  const auto& cc = chunk_sub_.counters();
  status_.chunks_rejected += static_cast<int64_t>(cc.decode_failures + cc.auth_rejected);
  status_.chunks_received += static_cast<int64_t>(cc.decode_failures + cc.auth_rejected);
  compute_stats_.reset();
  period_stats_.reset();
  status_pub_.publish(&status_);
  last_status_utime_ = utime;
  last_status_mono_ = monotonic_us();
}

void ServoNode::poll(int64_t now_monotonic_us) {
  if (have_state_ && !timed_out_ && now_monotonic_us - last_arrival_us_ > watchdog_us_) {
    timed_out_ = true;
    core_->on_state_timeout();
    rt_log(LogLevel::kWarn, "servo: no ARM_STATE for %lld ms: fault, waiting to re-sync",
           static_cast<long long>((now_monotonic_us - last_arrival_us_) / 1000));
    publish_status(last_state_utime_ + (now_monotonic_us - last_arrival_us_));
    return;
  }
  // Without ARM_STATE there is no tick to carry the status: publish on monotonic time.
  if ((!have_state_ || timed_out_) &&
      (last_status_mono_ == INT64_MIN || now_monotonic_us - last_status_mono_ >= status_period_us_)) {
    publish_status(have_state_ ? last_state_utime_ + (now_monotonic_us - last_arrival_us_) : 0);
  }
}

const gap::servo_status_t& ServoNode::status() const { return status_; }

}  // namespace gap::controller
