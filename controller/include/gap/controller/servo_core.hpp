#pragma once
/// @file servo_core.hpp
/// The servo's tick without any I/O: ARM_STATE in, ARM_COMMAND out, chunks and e-stops as
/// events. ServoNode wraps it with LCM; tests and benchmarks drive it directly with
/// synthetic sim-time states. After construction and prepare(), nothing here allocates,
/// locks, throws or logs other than through gap::rt_log.
///
/// State machine (servo_status_t.STATE_*):
///   WAITING --first valid ARM_STATE--> HOLDING --fresh chunk--> TRACKING
///   TRACKING --no chunk covers now + margin--> DECELERATING --at rest--> HOLDING
///   any --ESTOP engage / ARM_STATE FAULT_ESTOP edge--> ESTOP --ESTOP release--> HOLDING
///   any --watchdog / joint-count mismatch--> FAULT --valid state--> HOLDING (re-synced)
/// After expiry, an e-stop release or a fault, only a chunk whose observation is newer than
/// that moment is accepted (start guard).

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/servo_status_t.hpp>

#include <cstdint>

#include "gap/common/kinematics.hpp"
#include "gap/common/log.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/cartesian_guard.hpp"
#include "gap/controller/chunk_buffer.hpp"
#include "gap/controller/diff_ik.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/controller/trajectory.hpp"

namespace gap::controller {

/// Counters of the core since construction.
struct ServoCounters {
  uint64_t ticks = 0;                ///< ARM_STATE messages answered
  uint64_t states_rejected = 0;      ///< ARM_STATE with wrong joint count or non-finite q/dq
  uint64_t states_stale = 0;         ///< ARM_STATE whose utime did not advance (answered, not stepped)
  uint64_t state_gaps = 0;           ///< utime gaps beyond max_state_gap_ms (re-synced)
  uint64_t state_timeouts = 0;       ///< watchdog expiries reported through on_state_timeout()
  uint64_t expiries = 0;             ///< TRACKING -> DECELERATING transitions
  uint64_t source_timeouts = 0;      ///< of those: no accepted chunk within source_timeout_ms
  uint64_t estops = 0;               ///< e-stop engagements
  uint64_t commands_clamped = 0;     ///< ticks whose command a limit shaped
  uint64_t cartesian_limited = 0;    ///< of those, reshaped by CartesianGuard
  uint64_t position_brakes = 0;      ///< of those, with a joint braking for its position limit
  uint64_t guard_interventions = 0;  ///< final-check corrections (should stay 0)
};

class ServoCore {
 public:
  /// @throws std::invalid_argument if the robot has no joints or more than kMaxJoints.
  ServoCore(const RobotModel& robot, const ServoConfig& config);

  /// Size the arrays of `cmd` for this robot (allocates: call once, before the loop).
  void prepare(gap::arm_command_t* cmd) const;
  /// The tick: compute the command that answers `state` into `cmd` (prepared). Always writes
  /// a complete command, also for invalid states (then: the last command, or damping).
  /// `wall_us`: the monotonic clock now, for a servo that runs live beside its chunk source;
  /// kNoWallClock (in-process lockstep) keeps the tick a function of the messages alone.
  void tick(const gap::arm_state_t& state, gap::arm_command_t* cmd, int64_t wall_us = kNoWallClock) noexcept;
  /// A POLICY_ACTION chunk arrived (validated against the newest ARM_STATE time).
  ChunkResult on_chunk(const gap::action_chunk_t& chunk, int64_t wall_us = kNoWallClock) noexcept;
  /// No monotonic clock: the source timeout is judged on ARM_STATE time only.
  static constexpr int64_t kNoWallClock = INT64_MIN;
  /// An ESTOP message arrived: engage holds until an explicit release.
  void on_estop(const gap::estop_t& msg) noexcept;
  /// The watchdog saw no ARM_STATE for too long: FAULT until the next valid state, which
  /// re-synchronises from the measured joints (no blind commands).
  void on_state_timeout() noexcept;

  /// servo_status_t.STATE_* now.
  int8_t state() const noexcept { return state_; }
  /// Active faults (arm_state_t.FAULT_* reported by the hardware, servo_status_t.FAULT_*).
  int32_t fault_flags() const noexcept { return faults_ | hw_faults_; }
  /// Fill the state, fault and counter fields of a status message (timing is the node's).
  void fill_status(gap::servo_status_t* status) const noexcept;

  const ServoCounters& counters() const noexcept { return counters_; }
  const ChunkBuffer& chunks() const noexcept { return chunks_; }
  const JointTrajectory& trajectory() const noexcept { return traj_; }
  const DiffIk& ik() const noexcept { return ik_; }
  const CartesianGuard& cartesian_guard() const noexcept { return cart_guard_; }
  int num_joints() const noexcept { return n_; }
  double gripper_command() const noexcept { return gripper_cmd_; }
  double tracking_error_m() const noexcept { return track_err_m_; }
  double tracking_error_rad() const noexcept { return track_err_rad_; }
  double ik_residual() const noexcept { return ik_residual_; }
  /// Desired tool twist of the last tick (EE tracking) and the joint velocity target.
  const Twist& desired_twist() const noexcept { return twist_; }
  const JointVector& velocity_target() const noexcept { return dq_target_; }
  /// LimitFlag bits that shaped the last stepped tick's command (0: none).
  uint32_t limit_flags() const noexcept { return limit_flags_; }
  /// The newest ARM_STATE utime (the servo's clock), INT64_MIN before the first.
  int64_t now_us() const noexcept { return now_us_; }

 private:
  bool state_valid(const gap::arm_state_t& s) noexcept;
  void resync(const gap::arm_state_t& s) noexcept;
  void engage_estop() noexcept;
  Anchor make_anchor() const noexcept;
  uint32_t track_ee(const ReferenceSample& ref, double dt, JointVector* dq_des) noexcept;
  uint32_t track_joint(const ReferenceSample& ref, JointVector* dq_des) const noexcept;
  void write_command(gap::arm_command_t* cmd, const gap::arm_state_t* state) noexcept;
  void write_fallback(gap::arm_command_t* cmd) const noexcept;

  int n_ = 0;
  ServoConfig config_;
  EstopMode estop_mode_ = EstopMode::kHold;
  CommandMode command_mode_ = CommandMode::kPosition;
  std::array<AxisLimits, kMaxJoints> limits_{};
  std::array<double, kMaxJoints> hard_lower_{}, hard_upper_{};
  std::array<double, kMaxJoints> kp_{}, kd_{}, estop_kd_{};
  JointVector home_;
  double v_lin_max_ = 0.5, v_ang_max_ = 2.0, a_lin_max_ = 4.0, a_ang_max_ = 15.0;
  double gripper_rate_ = 2.0;
  int64_t expiry_margin_us_ = 0, lookahead_us_ = 0, max_gap_us_ = 20000;
  int64_t source_timeout_us_ = 300000;
  int64_t last_chunk_us_ = INT64_MIN;       ///< servo time of the newest accepted chunk
  int64_t last_chunk_wall_us_ = INT64_MIN;  ///< monotonic time of it (kNoWallClock: not given)

  JointTrajectory traj_;
  ChunkBuffer chunks_;
  DiffIk ik_;
  CartesianGuard cart_guard_;  // after ik_: uses its kinematics

  int8_t state_ = gap::servo_status_t::STATE_WAITING;
  int32_t faults_ = 0;
  int32_t hw_faults_ = 0;
  bool initialized_ = false;
  bool resync_ = false;
  bool estop_ = false;
  bool estop_damping_ = false;
  int64_t now_us_ = INT64_MIN;
  Twist twist_ = Twist::Zero();  // desired tool twist (rate-limited state)
  JointVector dq_target_;        // last joint velocity target given to the trajectory
  uint32_t limit_flags_ = 0;
  double gripper_cmd_ = 1.0;
  double gripper_ref_ = 1.0;
  JointVector last_q_, last_dq_;  // last command written (fallback for invalid states)
  bool have_command_ = false;
  double track_err_m_ = 0.0, track_err_rad_ = 0.0, ik_residual_ = 0.0;
  ServoCounters counters_;
  RateLimiter log_limit_{1000000};
};

}  // namespace gap::controller
