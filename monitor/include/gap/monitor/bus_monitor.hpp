#pragma once
/// @file bus_monitor.hpp
/// What gap-top shows and gap-launch's health lines report: every channel heard on the bus
/// (rate, age, drops, decode failures, judged against the channel's expected rate) and every
/// process that reports its health on a status channel (SERVO_STATUS, DRIVER_STATUS,
/// INFER_STATUS, SIM_TASK, CAMERA_STATUS, AUTH_STATUS per sender, EPISODE outcomes, ESTOP,
/// the arm's ARM_STATE fault flags). Fed raw messages with their arrival time, so it runs behind any LCM loop
/// and in tests without one. Not for the real-time path: it allocates.

#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "gap/monitor/channel_stats.hpp"

namespace gap::monitor {

enum class Health { kUnknown, kOk, kWarn, kBad };
const char* health_name(Health h) noexcept;  ///< "?", "ok", "WARN", "BAD"

/// What a channel of the contract is expected to do (docs/CHANNELS.md).
struct ChannelExpectation {
  double rate_hz = 0;      ///< 0: events, no rate expected
  double stale_s = 0;      ///< older than this (once heard): stale; 0: never stale
  bool critical = false;   ///< stale or slow is BAD (else WARN)
};
/// The expectation for `channel`; rate 0 and stale 0 for channels outside the contract.
ChannelExpectation expectation_for(const std::string& channel);

/// Names of the arm_state_t / servo_status_t FAULT_* bits set in `flags` ("STATE_TIMEOUT").
std::vector<std::string> fault_names(int32_t flags);

struct MonitorOptions {
  double window_s = 5.0;               ///< rate window
  double arm_state_stale_s = 0.1;      ///< the servo is unhealthy when ARM_STATE is older
  size_t ring_capacity = 32768;        ///< arrival times kept per channel
};

struct ChannelRow {
  std::string channel;
  std::string type;            ///< "arm_state_t"; "?" for a fingerprint none of ours
  int64_t count = 0;           ///< messages since listening started
  double rate_hz = 0;          ///< over the window
  int64_t in_window = 0;       ///< messages in the window
  double expected_hz = 0;      ///< 0: events / unknown
  double age_s = 0;            ///< since the newest message
  int64_t drops = 0;           ///< sequence gaps (a second publisher or a restart counts as a reset, not a drop)
  int64_t seq_resets = 0;
  int64_t decode_failures = 0; ///< our fingerprint, undecodable payload
  int64_t unknown_type = 0;    ///< messages with a fingerprint none of ours
  IntervalStats intervals;     ///< arrival intervals in the window
  Health health = Health::kUnknown;
  std::string reason;          ///< why not ok ("stale: 2.3 s", "rate 4.1 Hz < 50% of 10 Hz")
};

struct ProcessRow {
  std::string name;            ///< "servo", "arm", "sim", "infer", "driver:can", "camera:wrist", "auth:gap-servo", "episodes", "estop"
  std::string channel;         ///< the status channel it is read from
  std::string state;           ///< "TRACKING", "ENABLED", "pick_place seed 3", ...
  int32_t fault_flags = 0;
  std::vector<std::string> faults;
  double age_s = 0;            ///< since its newest status message
  nlohmann::json counters = nlohmann::json::object();
  std::string summary;         ///< counters as one short line
  Health health = Health::kUnknown;
  std::string reason;
};

struct Snapshot {
  int64_t now_us = 0;          ///< monitor clock
  int64_t wall_us = 0;         ///< wall clock at the snapshot (0 if not set by the caller)
  double window_s = 0;
  double listened_s = 0;       ///< since listening started
  int64_t total_messages = 0;
  std::vector<ChannelRow> channels;    ///< sorted by name
  /// In a fixed order: servo, arm, sim, driver:*, infer, camera:*, auth:* (one per AUTH_STATUS
  /// sender: BAD while its rejections grow within the window), episodes, estop.
  std::vector<ProcessRow> processes;
  Health overall = Health::kUnknown;   ///< the worst row; kUnknown when nothing was heard
  std::vector<std::pair<int64_t, std::string>> events;  ///< the newest state changes (time, text)
};

class BusMonitor {
 public:
  /// `start_us`: when listening started (rates are over at most the time since).
  BusMonitor(MonitorOptions options, int64_t start_us);
  ~BusMonitor();
  BusMonitor(const BusMonitor&) = delete;
  BusMonitor& operator=(const BusMonitor&) = delete;

  /// One raw message (an LCM payload) arrived at `now_us`.
  void on_message(const std::string& channel, const void* data, int size, int64_t now_us);
  Snapshot snapshot(int64_t now_us) const;
  const ChannelStats* stats(const std::string& channel) const;

  /// State changes reported on the status channels since the last call, message by message
  /// (so a fault the servo recovers from within one snapshot is not missed):
  /// "servo: TRACKING -> FAULT (STATE_TIMEOUT)", "servo: FAULT -> TRACKING (recovered after 0.12 s)".
  std::vector<std::string> take_events();
  /// The newest events (up to `n`) with their arrival time, kept for the dashboard.
  std::vector<std::pair<int64_t, std::string>> recent_events(size_t n) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The snapshot as one JSON document (gap-top --once --json); `url` is the LCM URL listened on.
nlohmann::json to_json(const Snapshot& s, const std::string& url);

struct RenderOptions {
  std::string url;
  bool color = true;     ///< ANSI colours (red BAD, yellow WARN, green ok)
  int width = 120;       ///< lines are cut to this many columns
};
/// The dashboard as text lines (no cursor control): header, channels, processes, and what to
/// check when nothing was heard.
std::vector<std::string> render(const Snapshot& s, const RenderOptions& options);

/// What to check when nothing is heard on `url`: the multicast route, the udpm TTL, the URL.
std::vector<std::string> quiet_hints(const std::string& url);

/// Watches process health across snapshots and says what changed, both ways:
/// "servo: BAD (FAULT, STATE_TIMEOUT: no ARM_STATE for 120 ms)" then "servo: recovered (TRACKING)".
class HealthWatch {
 public:
  /// Lines for the rows whose health or state changed since the previous call. A process
  /// first seen healthy says nothing (the ready lines already did); one first seen unhealthy
  /// does. Each new EPISODE outcome is a line too.
  std::vector<std::string> update(const Snapshot& s);

 private:
  struct Seen {
    Health health;
    std::string state;
  };
  std::map<std::string, Seen> seen_;
  int64_t episodes_stopped_ = 0;
};

/// One line for a periodic log: overall health, each process's state, the contract channels' rates.
std::string summary_line(const Snapshot& s);

}  // namespace gap::monitor
