#pragma once
/// @file teleop_node.hpp
/// The teleoperation node: an InputDevice's command -> POLICY_ACTION chunks through
/// gap-servo (the same contract as gap-expert and gap-infer) and EPISODE marks.
///
/// Each tick (rate_hz of the teleop clock) while engaged, the node advances a target pose by
/// the operator's velocity and publishes a KIND_EE_ABSOLUTE chunk: step i = target +
/// velocity (i + 1) dt, gripper likewise, obs_utime = the newest ARM_STATE. The target starts
/// at the measured tool when the operator engages and never leads the measured tool by more
/// than max_lead (no wind-up against a limit). Disengaged (deadman released, no input for
/// deadman_timeout_s, device lost, ARM_STATE stale): one stop chunk holding the target, then
/// nothing; the servo's chunk expiry brings the arm to a hold. Every limit is the servo's.
///
/// Episode marks: begin -> EVENT_START; success / failure -> EVENT_STOP with the label;
/// discard -> EVENT_DISCARD. With no episode open, success / failure / discard act on the
/// last one stopped (until the next begin): EVENT_RELABEL with the new label, or
/// EVENT_DISCARD for it (docs/teleop.md, "Episode marking").
///
///     gap::LcmNode node("memq://");
///     gap::teleop::TeleopNode teleop(node, config, device, &clock);
///     for (;;) { node.handle_pending(); teleop.step(); }

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/sim_task_t.hpp>

#include <Eigen/Geometry>

#include <array>
#include <cstdint>

#include "gap/common/clock.hpp"
#include "gap/common/episode.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/teleop/input_device.hpp"
#include "gap/teleop/teleop_config.hpp"

namespace gap::teleop {

/// EPISODE.steps of a discarded episode in logs from before episode_t::EVENT_DISCARD
/// (EVENT_STOP, success = false, steps = -1). gap-teleop now publishes EVENT_DISCARD;
/// readers still take the old encoding as a discard.
inline constexpr int32_t kDiscardedSteps = -1;

/// Whether `e` discards an episode: EVENT_DISCARD, or the old encoding above.
inline bool is_discard(const gap::episode_t& e) noexcept {
  return e.event == gap::episode_t::EVENT_DISCARD ||
         (e.event == gap::episode_t::EVENT_STOP && !e.success && e.steps == kDiscardedSteps);
}

struct TeleopCounters {
  uint64_t ticks = 0;               ///< chunk periods that passed
  uint64_t chunks = 0;              ///< POLICY_ACTION published (stop chunks included)
  uint64_t stop_chunks = 0;
  uint64_t engagements = 0;         ///< disengaged -> engaged
  uint64_t deadman_releases = 0;    ///< engaged -> the device's deadman released / device lost
  uint64_t deadman_timeouts = 0;    ///< engaged -> no input for deadman_timeout_s
  uint64_t stale_state = 0;         ///< ticks without a fresh ARM_STATE while the operator held the deadman
  uint64_t out_of_sync = 0;         ///< joint targets: ticks not engaged because a joint was beyond joint_sync_tolerance_rad
  uint64_t joint_mismatch = 0;      ///< joint targets: ticks whose joint count differs from ARM_STATE's
  uint64_t arm_stopped = 0;         ///< ticks with the arm e-stopped or disabled while the operator held the deadman
  uint64_t episodes_started = 0;
  uint64_t episodes_succeeded = 0;
  uint64_t episodes_failed = 0;
  uint64_t episodes_discarded = 0;     ///< EVENT_DISCARD: the open episode, or the last one after its stop
  uint64_t episodes_relabelled = 0;    ///< EVENT_RELABEL: the last episode's label changed after its stop
  /// start while open; stop / discard with no episode open or stopped since the last start;
  /// a relabel to the label it has
  uint64_t episode_requests_ignored = 0;
};

class TeleopNode {
 public:
  /// `clock`: the monotonic clock (nullptr) or a test's; unused with clock = "arm_state".
  /// Sizes every message now: step() allocates nothing afterwards (episode events aside,
  /// whose strings are preassigned).
  TeleopNode(gap::LcmNode& node, const TeleopConfig& config, InputDevice& device,
             const gap::Clock* clock = nullptr);

  /// Polls the device, publishes EPISODE for its requests and a chunk when one is due. Call
  /// often (every few ms, or after each ARM_STATE). Does nothing before the first ARM_STATE.
  void step() noexcept;
  /// Ends the session: a stop chunk if engaged, an open episode discarded.
  void shutdown() noexcept;

  bool engaged() const noexcept { return engaged_; }
  bool episode_open() const noexcept { return episode_open_; }
  bool quit_requested() const noexcept { return command_.quit; }
  const TeleopCounters& counters() const noexcept { return counters_; }
  const OperatorCommand& command() const noexcept { return command_; }
  int64_t session() const noexcept { return chunk_.session; }
  /// The teleop clock now [us].
  int64_t now_us() const noexcept;

 private:
  void tick(int64_t now_us) noexcept;
  void advance_target(const gap::arm_state_t& state) noexcept;
  void publish_chunk(const gap::arm_state_t& state) noexcept;
  void handle_requests() noexcept;
  void start_episode(const gap::arm_state_t& state) noexcept;
  void stop_episode(const gap::arm_state_t& state, bool success, bool discard) noexcept;
  void verdict_after_stop(const gap::arm_state_t& state, EpisodeRequest request) noexcept;
  void apply_gripper_request() noexcept;
  void velocities(Eigen::Vector3d* v, Eigen::Vector3d* w, double* g) const noexcept;

  TeleopConfig config_;
  InputDevice& device_;
  const gap::Clock* clock_;
  gap::MonotonicClock monotonic_;
  bool arm_state_clock_ = false;
  gap::LatestSubscription<gap::arm_state_t> state_sub_;
  gap::LatestSubscription<gap::sim_task_t> task_sub_;
  gap::LatestSubscription<gap::estop_t> estop_sub_;  ///< engaged e-stop: no chunks (re-anchor after the release)
  gap::Publisher<gap::action_chunk_t> chunk_pub_;
  gap::Publisher<gap::episode_t> episode_pub_;
  gap::action_chunk_t chunk_{};
  gap::episode_t event_{};
  OperatorCommand command_{};
  int64_t period_us_ = 100000;
  double dt_ = 0.1;
  int64_t next_tick_us_ = 0;
  bool ticking_ = false;
  bool engaged_ = false;
  Eigen::Vector3d target_p_ = Eigen::Vector3d::Zero();
  Eigen::Quaterniond target_q_ = Eigen::Quaterniond::Identity();
  double gripper_target_ = 1.0;
  bool gripper_known_ = false;
  Eigen::Vector3d last_v_ = Eigen::Vector3d::Zero();  ///< velocities of the last chunk [base frame]
  Eigen::Vector3d last_w_ = Eigen::Vector3d::Zero();
  double last_g_ = 0.0;
  GripperRequest pending_gripper_ = GripperRequest::kNone;  ///< applied at the next tick if engaged
  std::array<double, OperatorCommand::kMaxJointTargets> joint_target_{};  ///< joint mode: held target
  int num_joint_targets_ = 0;  ///< > 0: the chunks are KIND_JOINT
  // The open episode.
  bool episode_open_ = false;
  bool stopped_ = false;  ///< the last episode stopped (not discarded) and no start since: verdicts apply to it
  gap::EpisodeResult episode_{};
  int64_t episode_start_utime_ = 0;
  int64_t next_episode_ = 0;
  TeleopCounters counters_{};
};

}  // namespace gap::teleop
