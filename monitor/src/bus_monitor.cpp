#include "gap/monitor/bus_monitor.hpp"

#include <gap/arm_state_t.hpp>
#include <gap/auth_status_t.hpp>
#include <gap/camera_status_t.hpp>
#include <gap/driver_status_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/infer_status_t.hpp>
#include <gap/servo_status_t.hpp>
#include <gap/sim_task_t.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <deque>

#include "gap/common/channels.hpp"
#include "gap/monitor/decode.hpp"

namespace gap::monitor {

namespace ch = gap::channels;

const char* health_name(Health h) noexcept {
  switch (h) {
    case Health::kOk: return "ok";
    case Health::kWarn: return "WARN";
    case Health::kBad: return "BAD";
    case Health::kUnknown: break;
  }
  return "?";
}

ChannelExpectation expectation_for(const std::string& c) {
  // Stale bounds are generous against this VM's ms hiccups, yet well inside what a user
  // notices: ARM_STATE 100 ms is twice the servo's own watchdog.
  if (c == ch::kArmState || c == ch::kArmCommand) return {1000.0, 0.1, true};
  if (c == ch::kServoStatus || c == ch::kDriverStatus) return {10.0, 1.0, true};
  if (c == ch::kPolicyAction || c == ch::kExpertAction || c == ch::kPhase || c == ch::kInferStatus ||
      c == ch::kSimTask || c == ch::kExpertPhase || c == ch::kCameraWrist || c == ch::kCameraFront)
    return {10.0, 1.0, false};
  if (c == ch::kCameraStatus) return {0.0, 3.0, false};  // ~1 Hz per camera: the count of cameras varies
  if (c == ch::kAuthStatus) return {0.0, 5.0, false};    // ~1 Hz per process (auth status_ms), only with auth on
  return {};
}

std::vector<std::string> fault_names(int32_t flags) {
  static const std::pair<int32_t, const char*> kBits[] = {
      {gap::arm_state_t::FAULT_COMMAND_REJECTED, "COMMAND_REJECTED"},
      {gap::arm_state_t::FAULT_COMMAND_CLAMPED, "COMMAND_CLAMPED"},
      {gap::arm_state_t::FAULT_COMMAND_TIMEOUT, "COMMAND_TIMEOUT"},
      {gap::arm_state_t::FAULT_JOINT_LIMIT, "JOINT_LIMIT"},
      {gap::arm_state_t::FAULT_ESTOP, "ESTOP"},
      {gap::arm_state_t::FAULT_BUS, "BUS"},
      {gap::arm_state_t::FAULT_MOTOR, "MOTOR"},
      {gap::arm_state_t::FAULT_MISSING_REPLY, "MISSING_REPLY"},
      {gap::arm_state_t::FAULT_DISABLED, "DISABLED"},
      {gap::servo_status_t::FAULT_STATE_TIMEOUT, "STATE_TIMEOUT"},
      {gap::servo_status_t::FAULT_JOINT_MISMATCH, "JOINT_MISMATCH"},
  };
  std::vector<std::string> names;
  int32_t rest = flags;
  for (const auto& [bit, name] : kBits)
    if ((flags & bit) != 0) {
      names.emplace_back(name);
      rest &= ~bit;
    }
  if (rest != 0) names.push_back("0x" + [&] {
    char t[16];
    std::snprintf(t, sizeof t, "%x", static_cast<unsigned>(rest));
    return std::string(t);
  }());
  return names;
}

namespace {

// Transient, self-correcting conditions: worth a WARN, not a BAD.
constexpr int32_t kMinorFaults = gap::arm_state_t::FAULT_COMMAND_REJECTED | gap::arm_state_t::FAULT_COMMAND_CLAMPED |
                                 gap::arm_state_t::FAULT_JOINT_LIMIT;

Health worse(Health a, Health b) { return static_cast<int>(a) > static_cast<int>(b) ? a : b; }

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i > 0 ? sep : "") + v[i];
  return s;
}

/// `v` with `decimals` digits after the point.
std::string fixed(double v, int decimals) {
  char t[64];
  std::snprintf(t, sizeof t, "%.*f", decimals, v);
  return t;
}

void judge_faults(ProcessRow* row) {
  row->faults = fault_names(row->fault_flags);
  if (row->fault_flags == 0) return;
  const Health h = (row->fault_flags & ~kMinorFaults) != 0 ? Health::kBad : Health::kWarn;
  if (static_cast<int>(h) >= static_cast<int>(row->health)) {
    row->health = h;
    row->reason = join(row->faults, "|") + (row->reason.empty() ? "" : "; " + row->reason);
  }
}

void set(ProcessRow* row, Health h, const std::string& reason) {
  if (static_cast<int>(h) > static_cast<int>(row->health)) {
    row->health = h;
    row->reason = reason;
  } else if (h == row->health && h != Health::kOk && !reason.empty()) {
    row->reason += (row->reason.empty() ? "" : "; ") + reason;
  }
}

template <class T>
struct Latest {
  T msg{};
  int64_t at_us = 0;
  bool have = false;
};

const char* servo_state(int8_t s) {
  static const char* kNames[] = {"WAITING", "HOLDING", "TRACKING", "DECELERATING", "ESTOP", "FAULT"};
  return s >= 0 && s < 6 ? kNames[s] : "?";
}
const char* driver_state(int8_t s) {
  static const char* kNames[] = {"DISABLED", "ENABLING", "ENABLED", "DAMPING", "FAULT"};
  return s >= 0 && s < 5 ? kNames[s] : "?";
}
const char* camera_state(int8_t s) {
  static const char* kNames[] = {"OPENING", "STREAMING", "BACKOFF"};
  return s >= 0 && s < 3 ? kNames[s] : "?";
}

/// One process's AUTH_STATUS messages: the newest, and enough older ones to tell what grew
/// within the rate window (the counters are totals since that process started).
struct AuthHistory {
  std::deque<std::pair<int64_t, gap::auth_status_t>> kept;  // (arrival, message), oldest first

  void add(const gap::auth_status_t& m, int64_t now, double window_s) {
    // A process that restarted counts from zero again: its old totals are no baseline.
    if (!kept.empty() && (m.rejected < kept.back().second.rejected || m.messages_signed < kept.back().second.messages_signed))
      kept.clear();
    kept.emplace_back(now, m);
    const auto window_us = static_cast<int64_t>(window_s * 1e6);
    // Keep one message at or before the window's start (the baseline) and all after it.
    while (kept.size() >= 2 && kept[1].first <= now - window_us) kept.pop_front();
    while (kept.size() > 4096) kept.pop_front();  // a long window at a fast status_ms
  }
  const gap::auth_status_t& latest() const { return kept.back().second; }
  /// The newest message at or before `now - window` (else the oldest kept): what the latest
  /// is compared with. Only the first message heard: itself (nothing grew that we saw).
  const gap::auth_status_t& baseline(int64_t now, double window_s) const {
    const auto window_us = static_cast<int64_t>(window_s * 1e6);
    const gap::auth_status_t* b = &kept.front().second;
    for (const auto& [at, m] : kept)
      if (at <= now - window_us) b = &m;
    return *b;
  }
};

}  // namespace

struct BusMonitor::Impl {
  MonitorOptions options;
  int64_t start_us = 0;
  int64_t total = 0;
  struct Channel {
    explicit Channel(size_t capacity) : stats(capacity) {}
    ChannelStats stats;
    std::string type;
    int64_t unknown_type = 0;
  };
  std::map<std::string, Channel> channels;

  Latest<gap::servo_status_t> servo;
  Latest<gap::arm_state_t> arm;
  Latest<gap::sim_task_t> sim;
  Latest<gap::infer_status_t> infer;
  std::map<std::string, Latest<gap::driver_status_t>> drivers;   // by driver name
  std::map<std::string, Latest<gap::camera_status_t>> cameras;   // by camera name
  std::map<std::string, AuthHistory> auth;                        // by sender id
  Latest<gap::estop_t> estop;
  struct Episodes {
    int64_t started = 0, stopped = 0, succeeded = 0, discarded = 0;
    Latest<gap::episode_t> last_stop;
    int64_t last_at_us = 0;
  } episodes;

  // State changes, message by message: pending for take_events(), and the newest few kept.
  std::vector<std::string> pending;
  std::vector<std::pair<int64_t, std::string>> recent;
  std::map<std::string, std::pair<std::string, int64_t>> last_state;  // row -> (state, since when)

  void note_state(const std::string& who, const std::string& state, int32_t faults, bool healthy, int64_t now) {
    auto it = last_state.find(who);
    if (it == last_state.end()) {
      last_state[who] = {state, now};
      return;
    }
    if (it->second.first == state) return;
    std::string text = who + ": " + it->second.first + " -> " + state;
    if (faults != 0) text += " (" + join(fault_names(faults), "|") + ")";
    else if (healthy) text += " (after " + fixed(static_cast<double>(now - it->second.second) * 1e-6, 2) + " s)";
    it->second = {state, now};
    if (pending.size() < 1000) pending.push_back(text);  // bounded: a caller that never takes
    recent.emplace_back(now, text);
    if (recent.size() > 20) recent.erase(recent.begin());
  }

  template <class T>
  static bool decode(const void* data, int size, T* out) {
    return out->decode(data, 0, size) == size;
  }

  // The status types are decoded twice (once for the fingerprint check, once here): they
  // arrive at 10 Hz, so clarity wins.
  void on_status(const std::string& channel, const char* type, const void* data, int size, int64_t now) {
    const std::string t = type;
    if (t == "servo_status_t" && channel == ch::kServoStatus) {
      if (!decode(data, size, &servo.msg)) return;
      servo.at_us = now;
      servo.have = true;
      const int8_t st = servo.msg.state;
      note_state("servo", servo_state(st), servo.msg.fault_flags,
                 st == gap::servo_status_t::STATE_TRACKING || st == gap::servo_status_t::STATE_HOLDING, now);
    } else if (t == "arm_state_t" && channel == ch::kArmState) {
      if (decode(data, size, &arm.msg)) arm.at_us = now, arm.have = true;
    } else if (t == "sim_task_t") {
      if (decode(data, size, &sim.msg)) sim.at_us = now, sim.have = true;
    } else if (t == "infer_status_t") {
      if (decode(data, size, &infer.msg)) infer.at_us = now, infer.have = true;
    } else if (t == "driver_status_t") {
      gap::driver_status_t m{};
      if (!decode(data, size, &m)) return;
      const std::string name = m.driver.empty() ? "driver" : m.driver;
      note_state("driver:" + name, driver_state(m.state), m.fault_flags, m.state == gap::driver_status_t::STATE_ENABLED, now);
      drivers[name] = {m, now, true};
    } else if (t == "camera_status_t") {
      gap::camera_status_t m{};
      if (!decode(data, size, &m)) return;
      const std::string name = m.camera.empty() ? m.channel : m.camera;
      note_state("camera:" + name, camera_state(m.state), 0, m.state == gap::camera_status_t::STATE_STREAMING, now);
      cameras[name] = {m, now, true};
    } else if (t == "auth_status_t") {
      gap::auth_status_t m{};
      if (!decode(data, size, &m)) return;
      const std::string name = m.sender.empty() ? "?" : m.sender;
      note_state("auth:" + name, "key " + std::to_string(m.key_id), 0, true, now);  // a rotation is an event
      auth[name].add(m, now, options.window_s);
    } else if (t == "estop_t") {
      if (decode(data, size, &estop.msg)) estop.at_us = now, estop.have = true;
    } else if (t == "episode_t") {
      gap::episode_t m{};
      if (!decode(data, size, &m)) return;
      episodes.last_at_us = now;
      if (m.event == gap::episode_t::EVENT_START) {
        ++episodes.started;
      } else if (m.event == gap::episode_t::EVENT_STOP) {
        ++episodes.stopped;
        if (m.success) ++episodes.succeeded;
        if (!m.success && m.steps < 0) ++episodes.discarded;  // the discard convention of older logs
        episodes.last_stop = {m, now, true};
      } else if (m.event == 2) {  // EVENT_DISCARD (numbered here: older episode_t headers lack the name)
        ++episodes.discarded;
      }
    }
  }

  void on_message(const std::string& channel, const void* data, int size, int64_t now) {
    ++total;
    auto it = channels.find(channel);
    if (it == channels.end()) it = channels.emplace(channel, Channel(options.ring_capacity)).first;
    Channel& c = it->second;
    int64_t seq = 0;
    const bool has_seq = peek_seq(data, size, &seq);
    c.stats.on_message(now, has_seq, seq);
    const char* type = type_name_of(data, size);
    if (type == nullptr) {
      ++c.unknown_type;
      if (c.type.empty()) c.type = "?";
      return;
    }
    c.type = type;
    // A decode of every message: a channel whose payloads do not decode is what this monitor
    // exists to show. Images are the largest (a copy of ~50 kB at 10 Hz): cheap.
    if (check_decode(data, size) != DecodeStatus::kOk) {
      c.stats.on_decode_failure();
      return;
    }
    on_status(channel, type, data, size, now);
  }

  double age(int64_t at, int64_t now) const { return static_cast<double>(now - at) * 1e-6; }

  std::vector<ProcessRow> processes(int64_t now) const {
    std::vector<ProcessRow> rows;
    const ChannelStats* arm_stats = nullptr;
    if (auto it = channels.find(ch::kArmState); it != channels.end()) arm_stats = &it->second.stats;

    if (servo.have) {
      const auto& m = servo.msg;
      ProcessRow r;
      r.name = "servo";
      r.channel = ch::kServoStatus;
      r.state = servo_state(m.state);
      r.fault_flags = m.fault_flags;
      r.age_s = age(servo.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"ticks", m.ticks}, {"overruns", m.overruns}, {"state_timeouts", m.state_timeouts},
                    {"chunks_received", m.chunks_received}, {"chunks_rejected", m.chunks_rejected},
                    {"commands_clamped", m.commands_clamped}, {"compute_us_p99", m.compute_us_p99},
                    {"period_us_p99", m.period_us_p99}, {"tracking_error_m", m.tracking_error_m}};
      r.summary = "ticks " + std::to_string(m.ticks) + "  overruns " + std::to_string(m.overruns) + "  timeouts " +
                  std::to_string(m.state_timeouts) + "  chunks " + std::to_string(m.chunks_received) + " (" +
                  std::to_string(m.chunks_rejected) + " rej)  clamped " + std::to_string(m.commands_clamped) +
                  "  compute p99 " + (fixed(m.compute_us_p99, 0) + " us");
      if (m.state == gap::servo_status_t::STATE_FAULT || m.state == gap::servo_status_t::STATE_ESTOP)
        set(&r, Health::kBad, r.state);
      else if (m.state == gap::servo_status_t::STATE_WAITING)
        set(&r, Health::kWarn, "waiting for ARM_STATE");
      judge_faults(&r);
      if (r.age_s > expectation_for(ch::kServoStatus).stale_s) set(&r, Health::kBad, "no SERVO_STATUS for " + (fixed(r.age_s, 1) + " s"));
      if (arm_stats != nullptr && arm_stats->age_s(now) > options.arm_state_stale_s)
        set(&r, Health::kBad, "no ARM_STATE for " + (fixed(arm_stats->age_s(now) * 1e3, 0) + " ms"));
      rows.push_back(std::move(r));
    }
    if (arm.have) {
      const auto& m = arm.msg;
      ProcessRow r;
      r.name = "arm";
      r.channel = ch::kArmState;
      r.fault_flags = m.fault_flags;
      r.state = m.fault_flags == 0 ? "running" : join(fault_names(m.fault_flags), "|");  // not the seq: state changes are logged
      r.age_s = age(arm.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"seq", m.seq}, {"command_seq", m.command_seq}, {"gripper", m.gripper}};
      r.summary = "seq " + std::to_string(m.seq) + "  command_seq " + std::to_string(m.command_seq) + "  tool " + fixed(m.ee_position[0], 3) + " " +
                  fixed(m.ee_position[1], 3) + " " + fixed(m.ee_position[2], 3) + " m  gripper " +
                  fixed(m.gripper, 2);
      judge_faults(&r);
      if (r.age_s > options.arm_state_stale_s) set(&r, Health::kBad, "no ARM_STATE for " + (fixed(r.age_s * 1e3, 0) + " ms"));
      rows.push_back(std::move(r));
    }
    if (sim.have) {
      const auto& m = sim.msg;
      ProcessRow r;
      r.name = "sim";
      r.channel = ch::kSimTask;
      r.state = m.task + " seed " + std::to_string(m.seed) + " " + m.placement;
      r.age_s = age(sim.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"task", m.task}, {"seed", m.seed}, {"placement", m.placement}, {"elapsed_s", m.elapsed_s},
                    {"time_limit_s", m.time_limit_s}, {"success", m.success != 0}};
      r.summary = fixed(m.elapsed_s, 1) + " / " + (fixed(m.time_limit_s, 0) + " s") + (m.success ? "  success" : "");
      if (r.age_s > expectation_for(ch::kSimTask).stale_s) set(&r, Health::kBad, "no SIM_TASK for " + (fixed(r.age_s, 1) + " s"));
      rows.push_back(std::move(r));
    }
    for (const auto& [name, d] : drivers) {
      const auto& m = d.msg;
      ProcessRow r;
      r.name = "driver:" + name;
      r.channel = ch::kDriverStatus;
      r.state = driver_state(m.state);
      r.fault_flags = m.fault_flags;
      r.age_s = age(d.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"bus", m.bus}, {"cycle_hz", m.cycle_hz}, {"cycles", m.cycles}, {"missing_replies", m.missing_replies},
                    {"crc_errors", m.crc_errors}, {"error_frames", m.error_frames}, {"retries", m.retries},
                    {"commands_expired", m.commands_expired}, {"cycle_us_p99", m.cycle_us_p99}};
      r.summary = m.bus + "  " + (fixed(m.cycle_hz, 0) + " Hz") + "  missing " + std::to_string(m.missing_replies) + "  crc " +
                  std::to_string(m.crc_errors) + "  err frames " + std::to_string(m.error_frames) + "  expired " +
                  std::to_string(m.commands_expired);
      if (m.state == gap::driver_status_t::STATE_FAULT) set(&r, Health::kBad, "FAULT");
      else if (m.state != gap::driver_status_t::STATE_ENABLED) set(&r, Health::kWarn, r.state);
      judge_faults(&r);
      if (r.age_s > expectation_for(ch::kDriverStatus).stale_s) set(&r, Health::kBad, "no DRIVER_STATUS for " + (fixed(r.age_s, 1) + " s"));
      rows.push_back(std::move(r));
    }
    if (infer.have) {
      const auto& m = infer.msg;
      ProcessRow r;
      r.name = "infer";
      r.channel = ch::kInferStatus;
      r.state = m.model_id + " on " + m.device;
      r.age_s = age(infer.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"ticks", m.ticks}, {"published", m.published}, {"skipped_missing", m.skipped_missing},
                    {"skipped_stale", m.skipped_stale}, {"skipped_overrun", m.skipped_overrun},
                    {"decode_failures", m.decode_failures}, {"latency_ms_p99", m.latency_ms_p99}, {"rho", m.rho}};
      r.summary = "ticks " + std::to_string(m.ticks) + "  published " + std::to_string(m.published) + "  skipped " +
                  std::to_string(m.skipped_missing) + "/" + std::to_string(m.skipped_stale) + "/" +
                  std::to_string(m.skipped_overrun) + " (missing/stale/overrun)  latency p99 " +
                  (fixed(m.latency_ms_p99, 0) + " ms") + "  rho " + fixed(m.rho, 2);
      if (m.decode_failures > 0) set(&r, Health::kWarn, std::to_string(m.decode_failures) + " decode failures");
      if (r.age_s > expectation_for(ch::kInferStatus).stale_s) set(&r, Health::kBad, "no INFER_STATUS for " + (fixed(r.age_s, 1) + " s"));
      rows.push_back(std::move(r));
    }
    for (const auto& [name, c] : cameras) {
      const auto& m = c.msg;
      ProcessRow r;
      r.name = "camera:" + name;
      r.channel = ch::kCameraStatus;
      r.state = camera_state(m.state);
      r.age_s = age(c.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"source", m.source}, {"rate_hz", m.rate_hz}, {"target_hz", m.target_hz}, {"published", m.published},
                    {"dropped_stale", m.dropped_stale}, {"read_failures", m.read_failures},
                    {"reopen_count", m.reopen_count}, {"open_failures", m.open_failures}, {"last_error", m.last_error}};
      r.summary = m.channel + "  " + fixed(m.rate_hz, 1) + "/" + (fixed(m.target_hz, 0) + " Hz") + "  stale drops " +
                  std::to_string(m.dropped_stale) + "  read failures " + std::to_string(m.read_failures) + "  reopens " +
                  std::to_string(m.reopen_count) + (m.last_error.empty() ? "" : "  last error: " + m.last_error);
      if (m.state == gap::camera_status_t::STATE_BACKOFF) set(&r, Health::kBad, "BACKOFF: " + m.last_error);
      else if (m.state == gap::camera_status_t::STATE_OPENING) set(&r, Health::kWarn, "opening");
      if (r.age_s > expectation_for(ch::kCameraStatus).stale_s) set(&r, Health::kBad, "no CAMERA_STATUS for " + (fixed(r.age_s, 1) + " s"));
      rows.push_back(std::move(r));
    }
    for (const auto& [name, h] : auth) rows.push_back(auth_row(name, h, now));
    if (episodes.started + episodes.stopped > 0) {
      ProcessRow r;
      r.name = "episodes";
      r.channel = ch::kEpisode;
      r.state = std::to_string(episodes.succeeded) + "/" + std::to_string(episodes.stopped - episodes.discarded) + " ok";
      r.age_s = age(episodes.last_at_us, now);
      r.health = Health::kOk;
      r.counters = {{"started", episodes.started}, {"stopped", episodes.stopped}, {"succeeded", episodes.succeeded},
                    {"discarded", episodes.discarded}};
      r.summary = "started " + std::to_string(episodes.started) + "  discarded " + std::to_string(episodes.discarded);
      if (episodes.last_stop.have) {
        const auto& m = episodes.last_stop.msg;
        r.summary += "  last: #" + std::to_string(m.episode) + " " + m.task + " seed " + std::to_string(m.seed) + " " +
                     (m.success ? "success" : "failure") + " in " + (fixed(m.duration_s, 1) + " s");
        r.counters["last"] = {{"episode", m.episode}, {"task", m.task}, {"seed", m.seed}, {"success", m.success != 0},
                              {"duration_s", m.duration_s}};
      }
      rows.push_back(std::move(r));
    }
    if (estop.have) {
      ProcessRow r;
      r.name = "estop";
      r.channel = ch::kEstop;
      r.state = estop.msg.engage ? "ENGAGED" : "released";
      r.age_s = age(estop.at_us, now);
      r.health = Health::kOk;
      r.counters = {{"engage", estop.msg.engage != 0}, {"source", estop.msg.source}, {"reason", estop.msg.reason}};
      r.summary = "by " + estop.msg.source + (estop.msg.reason.empty() ? "" : ": " + estop.msg.reason);
      if (estop.msg.engage) set(&r, Health::kBad, "engaged by " + estop.msg.source);
      rows.push_back(std::move(r));
    }
    return rows;
  }

  /// One process's authentication: BAD while its rejections grow (within the rate window),
  /// WARN while refused key reloads grow or when its AUTH_STATUS went quiet.
  ProcessRow auth_row(const std::string& name, const AuthHistory& h, int64_t now) const {
    const auto& m = h.latest();
    const auto& b = h.baseline(now, options.window_s);
    ProcessRow r;
    r.name = "auth:" + name;
    r.channel = ch::kAuthStatus;
    r.state = "key " + std::to_string(m.key_id);
    r.age_s = age(h.kept.back().first, now);
    r.health = Health::kOk;
    const int64_t grew = m.rejected - b.rejected;
    const int64_t reload_failures_grew = m.key_reload_failures - b.key_reload_failures;
    r.counters = {{"sender", m.sender}, {"key_id", m.key_id}, {"key_reloads", m.key_reloads},
                  {"key_reload_failures", m.key_reload_failures}, {"messages_signed", m.messages_signed},
                  {"messages_verified", m.messages_verified}, {"fail_safe_accepted", m.fail_safe_accepted},
                  {"rejected", m.rejected}, {"rejected_in_window", grew},
                  {"rejected_by", {{"unsigned", m.rejected_unsigned}, {"bad_mac", m.rejected_bad_mac},
                                   {"unknown_key", m.rejected_unknown_key}, {"replay", m.rejected_replay},
                                   {"stale", m.rejected_stale}, {"sender", m.rejected_sender}}}};
    // The reasons that are not zero, e.g. "bad MAC 3, replay 1".
    const std::pair<const char*, int64_t> by[] = {{"unsigned", m.rejected_unsigned}, {"bad MAC", m.rejected_bad_mac},
                                                  {"unknown key", m.rejected_unknown_key}, {"replay", m.rejected_replay},
                                                  {"stale", m.rejected_stale}, {"sender", m.rejected_sender}};
    std::vector<std::string> reasons, grown;
    const int64_t was[] = {b.rejected_unsigned, b.rejected_bad_mac, b.rejected_unknown_key, b.rejected_replay,
                           b.rejected_stale, b.rejected_sender};
    for (size_t i = 0; i < 6; ++i) {
      if (by[i].second > 0) reasons.push_back(std::string(by[i].first) + " " + std::to_string(by[i].second));
      if (by[i].second > was[i]) grown.push_back(std::string(by[i].first) + " " + std::to_string(by[i].second - was[i]));
    }
    r.summary = "signed " + std::to_string(m.messages_signed) + "  verified " + std::to_string(m.messages_verified) +
                "  fail-safe " + std::to_string(m.fail_safe_accepted) + "  rejected " + std::to_string(m.rejected) +
                (reasons.empty() ? "" : " (" + join(reasons, ", ") + ")") + "  reloads " + std::to_string(m.key_reloads) +
                (m.key_reload_failures > 0 ? " (" + std::to_string(m.key_reload_failures) + " refused)" : "");
    if (grew > 0)
      set(&r, Health::kBad, std::to_string(grew) + " rejected in " + fixed(options.window_s, 0) + " s (" + join(grown, ", ") + ")");
    if (reload_failures_grew > 0) set(&r, Health::kWarn, "key reload refused (old key kept)");
    if (r.age_s > expectation_for(ch::kAuthStatus).stale_s) set(&r, Health::kWarn, "no AUTH_STATUS for " + (fixed(r.age_s, 1) + " s"));
    return r;
  }

  Snapshot snapshot(int64_t now) const {
    Snapshot s;
    s.now_us = now;
    s.window_s = options.window_s;
    s.listened_s = static_cast<double>(now - start_us) * 1e-6;
    s.total_messages = total;
    for (const auto& [name, c] : channels) {
      ChannelRow r;
      r.channel = name;
      r.type = c.type;
      r.count = c.stats.count();
      r.in_window = c.stats.count_in_window(now, options.window_s);
      r.rate_hz = c.stats.rate_hz(now, options.window_s, start_us);
      r.age_s = c.stats.age_s(now);
      r.drops = c.stats.drops();
      r.seq_resets = c.stats.seq_resets();
      r.decode_failures = c.stats.decode_failures();
      r.unknown_type = c.unknown_type;
      r.intervals = c.stats.intervals(now, options.window_s);
      const ChannelExpectation e = expectation_for(name);
      r.expected_hz = e.rate_hz;
      r.health = e.rate_hz > 0 || e.stale_s > 0 ? Health::kOk : Health::kUnknown;
      const Health bad = e.critical ? Health::kBad : Health::kWarn;
      const bool full_window = static_cast<double>(now - std::max(start_us, c.stats.first_us())) * 1e-6 >= options.window_s;
      if (e.stale_s > 0 && r.age_s > e.stale_s) {
        r.health = bad;
        r.reason = "stale: nothing for " + (fixed(r.age_s, 1) + " s");
      } else if (e.rate_hz > 0 && full_window && r.rate_hz < 0.5 * e.rate_hz) {
        r.health = bad;
        r.reason = "rate " + (fixed(r.rate_hz, 1) + " Hz") + " < 50% of " + (fixed(e.rate_hz, 0) + " Hz");
      }
      if (r.decode_failures > 0) {
        r.health = worse(r.health, Health::kWarn);
        r.reason += (r.reason.empty() ? "" : "; ") + std::to_string(r.decode_failures) + " undecodable";
      }
      s.overall = worse(s.overall, r.health == Health::kUnknown ? Health::kOk : r.health);
      s.channels.push_back(std::move(r));
    }
    s.processes = processes(now);
    s.events = recent;
    for (const auto& p : s.processes) s.overall = worse(s.overall, p.health);
    return s;
  }
};

BusMonitor::BusMonitor(MonitorOptions options, int64_t start_us) : impl_(std::make_unique<Impl>()) {
  impl_->options = options;
  impl_->start_us = start_us;
}
BusMonitor::~BusMonitor() = default;

void BusMonitor::on_message(const std::string& channel, const void* data, int size, int64_t now_us) {
  impl_->on_message(channel, data, size, now_us);
}
Snapshot BusMonitor::snapshot(int64_t now_us) const { return impl_->snapshot(now_us); }
std::vector<std::string> BusMonitor::take_events() {
  std::vector<std::string> out;
  out.swap(impl_->pending);
  return out;
}
std::vector<std::pair<int64_t, std::string>> BusMonitor::recent_events(size_t n) const {
  const auto& r = impl_->recent;
  return {r.end() - static_cast<std::ptrdiff_t>(std::min(n, r.size())), r.end()};
}
const ChannelStats* BusMonitor::stats(const std::string& channel) const {
  auto it = impl_->channels.find(channel);
  return it == impl_->channels.end() ? nullptr : &it->second.stats;
}

nlohmann::json to_json(const Snapshot& s, const std::string& url) {
  nlohmann::json j;
  j["url"] = url;
  j["wall_utime"] = s.wall_us;
  j["window_s"] = s.window_s;
  j["listened_s"] = s.listened_s;
  j["total_messages"] = s.total_messages;
  j["heard"] = s.total_messages > 0;
  j["overall"] = health_name(s.overall);
  j["healthy"] = s.total_messages > 0 && (s.overall == Health::kOk || s.overall == Health::kUnknown);
  j["channels"] = nlohmann::json::array();
  for (const auto& r : s.channels) {
    j["channels"].push_back({{"channel", r.channel},
                             {"type", r.type},
                             {"count", r.count},
                             {"in_window", r.in_window},
                             {"rate_hz", r.rate_hz},
                             {"expected_hz", r.expected_hz},
                             {"age_ms", r.age_s * 1e3},
                             {"drops", r.drops},
                             {"seq_resets", r.seq_resets},
                             {"decode_failures", r.decode_failures},
                             {"unknown_type", r.unknown_type},
                             {"interval_ms",
                              {{"n", r.intervals.intervals},
                               {"min", r.intervals.min_s * 1e3},
                               {"max", r.intervals.max_s * 1e3},
                               {"mean", r.intervals.mean_s * 1e3},
                               {"std", r.intervals.std_s * 1e3}}},
                             {"health", health_name(r.health)},
                             {"reason", r.reason}});
  }
  j["processes"] = nlohmann::json::array();
  for (const auto& p : s.processes) {
    j["processes"].push_back({{"name", p.name},
                              {"channel", p.channel},
                              {"state", p.state},
                              {"fault_flags", p.fault_flags},
                              {"faults", p.faults},
                              {"age_ms", p.age_s * 1e3},
                              {"counters", p.counters},
                              {"health", health_name(p.health)},
                              {"reason", p.reason}});
  }
  if (s.total_messages == 0) j["hints"] = quiet_hints(url);
  return j;
}

std::vector<std::string> quiet_hints(const std::string& url) {
  std::vector<std::string> h;
  h.push_back("nothing heard on " + url + ". Check:");
  h.push_back("  - is a stack running with the same LCM URL? (gap-launch's [launch] lcm_url, $LCM_DEFAULT_URL, --lcm-url)");
  if (url.rfind("udpm://", 0) == 0) {
    h.push_back("  - the multicast route: `ip route get 239.255.76.67` must name a device; without a default route add");
    h.push_back("    `sudo ip link set lo multicast on; sudo ip route add 239.0.0.0/8 dev lo` (one host) or `dev <nic>` (several)");
    h.push_back("  - the udpm TTL: ttl=0 keeps traffic on this host; publishers on another host need ttl=1 in both URLs");
    h.push_back("  - a firewall dropping UDP multicast on the port of the URL");
    h.push_back("  (docs/MONITORING.md, docs/ROBOT-PC.md)");
  }
  return h;
}

namespace {

const char* color_of(Health h) {
  switch (h) {
    case Health::kOk: return "\033[32m";
    case Health::kWarn: return "\033[33m";
    case Health::kBad: return "\033[1;31m";
    case Health::kUnknown: break;
  }
  return "";
}

std::string cut(const std::string& s, int width) {
  return width > 0 && static_cast<int>(s.size()) > width ? s.substr(0, static_cast<size_t>(width)) : s;
}

std::string clock_text(int64_t wall_us) {
  if (wall_us <= 0) return "";
  const time_t secs = static_cast<time_t>(wall_us / 1000000);
  tm t{};
  gmtime_r(&secs, &t);
  char text[48];
  std::snprintf(text, sizeof text, "%02d:%02d:%02d.%03d UTC", t.tm_hour, t.tm_min, t.tm_sec,
                static_cast<int>((wall_us / 1000) % 1000));
  return text;
}

}  // namespace

std::vector<std::string> render(const Snapshot& s, const RenderOptions& o) {
  std::vector<std::string> lines;
  auto paint = [&](Health h, const std::string& text) {
    const std::string c = cut(text, o.width);
    return o.color && h != Health::kUnknown ? color_of(h) + c + "\033[0m" : c;
  };
  char head[512];
  std::snprintf(head, sizeof head, "gap-top  %s  updated %s  window %.1f s  %lld msgs  overall %s", o.url.c_str(),
                clock_text(s.wall_us).c_str(), s.window_s, static_cast<long long>(s.total_messages),
                s.total_messages == 0 ? "nothing heard" : health_name(s.overall));
  lines.push_back(paint(s.total_messages == 0 ? Health::kWarn : s.overall, head));
  lines.emplace_back();
  if (s.total_messages == 0) {
    char t[128];
    std::snprintf(t, sizeof t, "listening for %.0f s ...", s.listened_s);
    lines.emplace_back(t);
    for (const auto& h : quiet_hints(o.url)) lines.push_back(cut(h, o.width));
    return lines;
  }
  char row[512];
  std::snprintf(row, sizeof row, "%-16s %-16s %10s %8s %9s %9s %7s %7s %6s  %s", "CHANNEL", "TYPE", "RATE Hz", "EXPECT",
                "AGE ms", "COUNT", "DROPS", "DECFAIL", "HEALTH", "WHY");
  lines.emplace_back(cut(row, o.width));
  for (const auto& r : s.channels) {
    std::snprintf(row, sizeof row, "%-16s %-16s %10.1f %8s %9.0f %9lld %7lld %7lld %6s  %s", r.channel.c_str(),
                  r.type.c_str(), r.rate_hz, r.expected_hz > 0 ? fixed(r.expected_hz, 0).c_str() : "-", r.age_s * 1e3,
                  static_cast<long long>(r.count), static_cast<long long>(r.drops),
                  static_cast<long long>(r.decode_failures), health_name(r.health), r.reason.c_str());
    lines.push_back(paint(r.health, row));
  }
  lines.emplace_back();
  std::snprintf(row, sizeof row, "%-14s %-24s %-6s %8s  %s", "PROCESS", "STATE", "HEALTH", "AGE ms", "FAULTS / WHY | COUNTERS");
  lines.emplace_back(cut(row, o.width));
  if (s.processes.empty())
    lines.emplace_back("(no status channel heard: SERVO_STATUS, DRIVER_STATUS, INFER_STATUS, SIM_TASK, CAMERA_STATUS, AUTH_STATUS, EPISODE)");
  for (const auto& p : s.processes) {
    const std::string why = p.reason.empty() ? p.summary : p.reason + " | " + p.summary;
    std::snprintf(row, sizeof row, "%-14s %-24s %-6s %8.0f  %s", p.name.c_str(), p.state.c_str(), health_name(p.health),
                  p.age_s * 1e3, why.c_str());
    lines.push_back(paint(p.health, row));
  }
  if (!s.events.empty()) {
    lines.emplace_back();
    lines.emplace_back("RECENT STATE CHANGES");
    const size_t from = s.events.size() > 5 ? s.events.size() - 5 : 0;
    for (size_t i = from; i < s.events.size(); ++i)
      lines.push_back(cut(fixed(static_cast<double>(s.now_us - s.events[i].first) * 1e-6, 1) + " s ago  " + s.events[i].second, o.width));
  }
  return lines;
}

std::vector<std::string> HealthWatch::update(const Snapshot& s) {
  std::vector<std::string> out;
  for (const auto& p : s.processes) {
    if (p.name == "episodes") {
      // Episode outcomes, one line each (several stops between two updates: the last one's).
      const int64_t stopped = p.counters.value("stopped", int64_t{0});
      if (stopped > episodes_stopped_ && p.counters.contains("last")) {
        const auto& l = p.counters["last"];
        out.push_back("episode #" + std::to_string(l.value("episode", int64_t{0})) + " " + l.value("task", std::string()) +
                      " seed " + std::to_string(l.value("seed", int64_t{0})) + ": " +
                      (l.value("success", false) ? "success" : "failure") + " in " +
                      (fixed(l.value("duration_s", 0.0), 1) + " s") + " (" + p.state + " so far)");
      }
      episodes_stopped_ = stopped;
      continue;
    }
    auto it = seen_.find(p.name);
    const bool bad = p.health == Health::kBad || p.health == Health::kWarn;
    if (it == seen_.end()) {
      if (bad) out.push_back(p.name + ": " + health_name(p.health) + " (" + p.state + (p.reason.empty() ? "" : ": " + p.reason) + ")");
      seen_[p.name] = {p.health, p.state};
      continue;
    }
    Seen& was = it->second;
    if (was.health == p.health && (was.state == p.state || !bad)) continue;
    if (bad) {
      out.push_back(p.name + ": " + health_name(p.health) + " (" + p.state + (p.reason.empty() ? "" : ": " + p.reason) + ")");
    } else if (was.health == Health::kBad || was.health == Health::kWarn) {
      out.push_back(p.name + ": recovered (" + p.state + ")");
    }
    was = {p.health, p.state};
  }
  return out;
}

std::string summary_line(const Snapshot& s) {
  if (s.total_messages == 0) return "health: nothing heard on the bus";
  std::string line = std::string("health ") + health_name(s.overall) + ":";
  for (const auto& p : s.processes) {
    line += " " + p.name + " " + p.state;
    if (p.health != Health::kOk) line += std::string(" [") + health_name(p.health) + "]";
    line += ";";
  }
  std::string rates;
  for (const auto& r : s.channels) {
    if (r.expected_hz <= 0) continue;
    rates += " " + r.channel + " " + fixed(r.rate_hz, 0);
  }
  if (!rates.empty()) line += " Hz:" + rates;
  return line;
}

}  // namespace gap::monitor
