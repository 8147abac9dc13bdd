#pragma once
/// @file servo_node.hpp
/// gap-servo as an in-process node: ServoCore wired to LCM. Runs the same over memq://
/// (lockstep with gap-sim in one process, one LcmNode shared by all nodes) and udpm://.
///
/// Lockstep over memq://: sim publishes ARM_STATE(seq k) -> node.handle_pending() (the servo
/// answers with ARM_COMMAND, state_seq = k, utime = the state's utime) -> node.handle_pending()
/// (the sim receives it) -> sim steps to k + 1.

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/servo_status_t.hpp>

#include <cstdint>
#include <memory>

#include "gap/common/lcm_node.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/common/stats.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/controller/servo_core.hpp"

namespace gap::controller {

class ServoNode {
 public:
  /// Subscribes ARM_STATE, POLICY_ACTION and ESTOP on `node` and answers every ARM_STATE with
  /// exactly one ARM_COMMAND, published from inside the ARM_STATE handler (so over memq://
  /// the command is delivered on the next node.handle_pending()). Publishes SERVO_STATUS at
  /// 10 Hz of ARM_STATE time. `node` must outlive the ServoNode; `robot` may not (copied).
  /// @throws std::invalid_argument if the robot has no joints or more than kMaxJoints.
  ServoNode(gap::LcmNode& node, const gap::RobotModel& robot, const ServoConfig& config);
  ~ServoNode();
  ServoNode(const ServoNode&) = delete;
  ServoNode& operator=(const ServoNode&) = delete;

  /// Housekeeping outside the tick (watchdog on missing ARM_STATE, status while no state
  /// arrives): call regularly with monotonic time, e.g. after each node.handle_for(timeout).
  void poll(int64_t now_monotonic_us);

  /// Real time only (gap-servo's loop, never lockstep): when this process itself was stalled
  /// for longer than the watchdog (SIGSTOP, a starved VM) while ARM_STATEs queued up,
  /// answering each of them now would replay the stall's stretch of trajectory within
  /// milliseconds: motion without a fresh chunk. With the guard on, the first state after
  /// such a gap (or after a watchdog timeout) faults like a state timeout (chunks dropped),
  /// states are not answered until they arrive live again (kLivePairs in a row about as far
  /// apart in arrival as in stamp, or kMaxDrainUs), and the first live one re-syncs: holding
  /// where the arm is, until a chunk computed after it arrives.
  /// Off by default: in lockstep a gap in wall time is only the machine being slow.
  void guard_stalls(bool on) noexcept { guard_stalls_ = on; }
  /// A live servo (gap-servo) judges `chunk.source_timeout_ms` on the monotonic clock as well
  /// as on ARM_STATE time: the source is gone only when silent on both, so a sim running
  /// faster than real time does not stop the arm for a source that is on time in wall time.
  /// Off by default: in-process lockstep stays a function of the messages (deterministic).
  void source_timeout_on_wall_clock(bool on) noexcept { wall_clock_ = on; }
  /// Stalls the guard caught (each also counts as a state timeout).
  int64_t stalls() const noexcept { return stalls_; }
  /// The latest status contents (also what was last published on SERVO_STATUS).
  const gap::servo_status_t& status() const;

  /// The tick logic, for inspection (tests, tools).
  const ServoCore& core() const noexcept { return *core_; }
  /// The last command published.
  const gap::arm_command_t& last_command() const noexcept { return cmd_; }

 private:
  void on_state(const gap::arm_state_t& msg) noexcept;
  void tick(const gap::arm_state_t& msg, int64_t t0_ns) noexcept;
  bool admit_after_stall(const gap::arm_state_t& msg, int64_t arrival_us) noexcept;
  void on_chunk(const gap::action_chunk_t& msg) noexcept;
  void on_estop(const gap::estop_t& msg) noexcept;
  void publish_status(int64_t utime) noexcept;

  gap::LcmNode& node_;
  ServoConfig config_;
  std::unique_ptr<ServoCore> core_;
  gap::LatestSubscription<gap::arm_state_t> state_sub_;
  gap::LatestSubscription<gap::action_chunk_t> chunk_sub_;
  gap::LatestSubscription<gap::estop_t> estop_sub_;
  gap::Publisher<gap::arm_command_t> cmd_pub_;
  gap::Publisher<gap::servo_status_t> status_pub_;
  gap::arm_command_t cmd_{};
  gap::servo_status_t status_{};
  gap::DurationStats compute_stats_;
  gap::DurationStats period_stats_;
  int64_t overruns_ = 0;
  int64_t last_arrival_us_ = 0;   // monotonic
  int64_t last_state_utime_ = 0;  // ARM_STATE clock
  int64_t last_status_utime_ = INT64_MIN;
  int64_t last_status_mono_ = INT64_MIN;
  bool have_state_ = false;
  bool timed_out_ = false;
  bool guard_stalls_ = false;
  bool wall_clock_ = false;
  static constexpr int kLivePairs = 3;
  static constexpr int64_t kMaxDrainUs = 1000000;
  bool draining_ = false;  // after a stall: states are not answered until they arrive live
  int live_pairs_ = 0;
  int64_t drain_start_us_ = 0;
  int64_t drain_prev_arrival_us_ = 0;
  int64_t drain_prev_utime_ = 0;
  int64_t stalls_ = 0;
  int64_t watchdog_us_ = 50000;
  int64_t status_period_us_ = 100000;
};

}  // namespace gap::controller
