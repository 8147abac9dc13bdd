#pragma once
/// @file monitor.hpp
/// gap-soak's independent listener: its own LCM instance on the stack's URL, checking from
/// outside the processes what the issue asks for (docs/soak.md, "What is checked"):
///  - every ARM_COMMAND finite and inside the robot description's limits;
///  - after the command source (gap-expert) or gap-servo is killed or frozen, the arm at rest
///    within `deadline_s` of that moment (of a chunk still in flight then: its arrival), where
///    rest only counts once the servo has stopped following the last chunk (its end, or the
///    servo's source timeout after its arrival), and then no motion until a fresh chunk;
///  - per channel: messages received, gaps in `seq`, the soak's own injected messages.
/// All times of the checks are message timestamps (ARM_STATE utime: sim time), not wall time.

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <unordered_set>
#include <vector>

#include "gap/common/robot_model.hpp"
#include "gap/soak/garbage.hpp"

namespace lcm {
class LCM;
class ReceiveBuffer;
}  // namespace lcm

namespace gap::soak {

/// FNV-1a over channel and payload: how the listener and the log check recognise the soak's
/// own injected messages.
uint64_t message_hash(const std::string& channel, const uint8_t* data, size_t size) noexcept;

/// The `seq` of a gap-stack message if `data` starts with the fingerprint of the channel's type
/// (every gap type begins with utime, seq), else -1.
int64_t message_seq(const std::string& channel, const uint8_t* data, size_t size) noexcept;

/// Counts seq runs of one channel: a new run when seq does not increase (a restarted
/// publisher), missing messages when it jumps forward.
struct SeqCounter {
  uint64_t messages = 0, runs = 0, missing = 0;
  int64_t last = -1;
  int64_t first_gap_after = -1;  ///< seq after which the first gap began (-1: none)
  bool any = false;
  /// @return the number of messages missing before this one (0 normally).
  uint64_t add(int64_t seq) noexcept;
  uint64_t published() const noexcept { return messages + missing; }
};

struct RestParams {
  double deadline_s = 0.5;       ///< the issue's bound after the source's death (with source_timeout_s 0:
                                 ///< after its last chunk's end, which the servo then executes whole)
  double window_s = 0.2;         ///< at rest from t: every state and command in [t, t + window_s] is still
  double rest_velocity = 0.05;   ///< [rad/s] max |dq| measured (ARM_STATE) and commanded (ARM_COMMAND) at rest
  double rest_drift = 1e-3;      ///< [rad] max change of the commanded q within the window
  double motion_velocity = 0.1;  ///< [rad/s] max |dq| measured after rest, before a fresh chunk
  double motion_drift = 5e-3;    ///< [rad] max distance of the commanded q from the measured q at rest meanwhile
  double reset_gap_s = 0.05;     ///< an ARM_STATE utime jump beyond this is a sim reset / restart
  double expiry_margin_s = 0.0;  ///< gap-servo's chunk.expiry_margin_ms (config/servo.toml)
  double source_timeout_s = 0.3; ///< gap-servo's chunk.source_timeout_ms (config/servo.toml)
  double stop_slack_s = 0.05;    ///< the servo's and this listener's view of a chunk's arrival may differ
};

class Monitor {
 public:
  Monitor(const std::string& lcm_url, const gap::RobotModel& robot, RestParams params);
  ~Monitor();
  Monitor(const Monitor&) = delete;
  Monitor& operator=(const Monitor&) = delete;

  /// Starts / stops the listening thread.
  void start();
  void stop();

  /// The command path stops: `source` is "expert" (chunks stop; the servo may finish the
  /// last one) or "servo" (commands stop; gap-sim holds after its command timeout).
  /// `restarts`: killed or terminated (a new instance will come), not frozen.
  void source_down(const std::string& source, const std::string& fault, bool restarts);
  /// The source is back (SIGCONT) or restarted: the next real chunk after this is fresh. (A
  /// restarted source is also recognised from its messages: a new chunk session, a new servo
  /// seq run.)
  void source_up();

  /// Checks one message as if it had arrived on the bus (tests; replays of a recording).
  void feed(const std::string& channel, const void* data, size_t size);

  /// Between faults, on a healthy stack: ARM_STATE silences then measure machine stalls.
  void set_quiet(bool quiet);

  /// Publishes hostile bytes, remembered so that the checks and the log check skip them.
  void inject(const Garbage& g);
  Templates templates();

  /// Wall-clock ages [s] of the newest real ARM_STATE, ARM_COMMAND and POLICY_ACTION
  /// (infinity before the first).
  struct Ages { double state = 1e9, command = 1e9, chunk = 1e9; };
  Ages ages();
  bool injected(uint64_t hash);
  /// Record a violation found outside the listener (orphans, logs, recovery).
  void add_violation(const std::string& kind, nlohmann::json detail);
  size_t violations();
  /// Everything counted so far.
  nlohmann::json report();

 private:
  /// Sim time the servo stops following a chunk ending at `chunk_end_s` that arrived at `arrival_s`.
  double servo_stop_s(double chunk_end_s, double arrival_s) const noexcept;
  struct RestCheck;
  void on_message(const lcm::ReceiveBuffer* rbuf, const std::string& channel);
  void on_state(const gap::arm_state_t& s, int64_t now);
  void on_command(const gap::arm_command_t& c);
  void on_chunk(const gap::action_chunk_t& c, int64_t now);
  void violation_locked(const std::string& kind, nlohmann::json detail);
  void finish_check_locked(const std::string& outcome);

  std::unique_ptr<lcm::LCM> lcm_;
  std::unique_ptr<lcm::LCM> pub_;
  std::vector<gap::JointLimits> limits_;
  RestParams params_;
  std::thread thread_;
  std::atomic<bool> running_{false};

  std::mutex mutex_;
  std::unordered_set<uint64_t> injected_;
  std::map<std::string, uint64_t> injected_by_kind_, injected_by_channel_;
  struct ChannelStats {
    uint64_t received = 0, injected_seen = 0, undecodable = 0;
    SeqCounter seq;
  };
  std::map<std::string, ChannelStats> channels_;
  Templates templates_;
  int64_t last_state_wall_ = 0, last_command_wall_ = 0, last_chunk_wall_ = 0;
  int64_t last_state_utime_ = -1;
  double max_state_gap_wall_s_ = 0.0;   // listener-side stall indicator
  bool quiet_ = false;
  double max_quiet_state_gap_wall_s_ = 0.0;  // the same, only between faults
  uint64_t quiet_stalls_ = 0;                // ARM_STATE silences > 20 ms between faults
  double last_chunk_end_s_ = 0.0;       // [s] sim time the newest real chunk covers to
  double last_chunk_arrival_s_ = 0.0;   // [s] sim time (newest ARM_STATE) when it arrived
  std::vector<double> last_cmd_q_;
  uint64_t commands_checked_ = 0, command_violations_ = 0;
  std::unique_ptr<RestCheck> check_;
  uint64_t checks_started_ = 0;
  std::map<std::string, uint64_t> check_outcomes_;
  double max_rest_after_down_s_ = 0.0, max_rest_after_expiry_s_ = 0.0;
  std::vector<double> rest_after_down_s_;
  uint64_t violation_count_ = 0;
  std::map<std::string, uint64_t> violations_by_kind_;
  nlohmann::json violation_details_ = nlohmann::json::array();
};

}  // namespace gap::soak
