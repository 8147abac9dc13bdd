#include "gap/soak/monitor.hpp"

#include <gap/camera_status_t.hpp>
#include <gap/driver_status_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/expert_phase_t.hpp>
#include <gap/image_t.hpp>
#include <gap/infer_status_t.hpp>
#include <gap/phase_t.hpp>
#include <gap/servo_status_t.hpp>
#include <gap/sim_control_t.hpp>
#include <gap/sim_task_t.hpp>

#include <algorithm>
#include <cmath>
#include <lcm/lcm-cpp.hpp>
#include <stdexcept>

#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"

namespace gap::soak {

namespace {

constexpr size_t kMaxDetails = 100;

int64_t read_be64(const uint8_t* p) noexcept {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | p[i];
  return static_cast<int64_t>(v);
}

int64_t channel_hash(const std::string& ch) noexcept {
  using namespace gap::channels;
  if (ch == kArmState) return gap::arm_state_t::getHash();
  if (ch == kArmCommand) return gap::arm_command_t::getHash();
  if (ch == kPolicyAction || ch == kExpertAction) return gap::action_chunk_t::getHash();
  if (ch == kServoStatus) return gap::servo_status_t::getHash();
  if (ch == kSimTask) return gap::sim_task_t::getHash();
  if (ch == kExpertPhase) return gap::expert_phase_t::getHash();
  if (ch == kCameraWrist || ch == kCameraFront) return gap::image_t::getHash();
  if (ch == kCameraStatus) return gap::camera_status_t::getHash();
  if (ch == kEpisode) return gap::episode_t::getHash();
  if (ch == kInferStatus) return gap::infer_status_t::getHash();
  if (ch == kPhase) return gap::phase_t::getHash();
  if (ch == kDriverStatus) return gap::driver_status_t::getHash();
  if (ch == kEstop) return gap::estop_t::getHash();
  if (ch == kSimControl) return gap::sim_control_t::getHash();
  return 0;
}

template <typename T>
bool decode(const lcm::ReceiveBuffer* rbuf, T* msg) {
  return msg->decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) >= 0;
}

bool all_finite(const std::vector<double>& v) {
  return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
}

double max_abs(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = std::max(m, std::abs(x));
  return m;
}

double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return 0.0;
  double m = 0.0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

}  // namespace

uint64_t message_hash(const std::string& channel, const uint8_t* data, size_t size) noexcept {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](uint8_t b) {
    h ^= b;
    h *= 1099511628211ull;
  };
  for (char c : channel) mix(static_cast<uint8_t>(c));
  mix(0);
  for (size_t i = 0; i < size; ++i) mix(data[i]);
  return h;
}

int64_t message_seq(const std::string& channel, const uint8_t* data, size_t size) noexcept {
  const int64_t hash = channel_hash(channel);
  if (hash == 0 || size < 24 || read_be64(data) != hash) return -1;
  return read_be64(data + 16);
}

uint64_t SeqCounter::add(int64_t seq) noexcept {
  ++messages;
  uint64_t lost = 0;
  if (!any || seq <= last) {
    ++runs;  // first message, or the publisher started again
  } else if (seq > last + 1) {
    lost = static_cast<uint64_t>(seq - last - 1);
    missing += lost;
    if (first_gap_after < 0) first_gap_after = last;
  }
  any = true;
  last = seq;
  return lost;
}

struct Monitor::RestCheck {
  std::string source, fault;
  double down_s = 0, expiry_s = 0, deadline_s = 0;
  bool up = false;
  bool restarts = false;       // killed / terminated: a new instance shows itself in its messages
  int64_t session = 0;         // expert: the session of its newest chunk at the stop
  int64_t command_seq = -1;    // servo: the seq of its newest command at the stop
  bool at_rest = false;
  double candidate_s = -1;
  std::vector<double> candidate_cmd;
  double rest_s = 0;
  std::vector<double> rest_q;  // measured joints when the rest began: the reference of commanded motion
  std::vector<double> candidate_q;
  uint64_t chunks_in_flight = 0, resets = 0;
  double max_dq_waiting = 0;
};

Monitor::Monitor(const std::string& lcm_url, const gap::RobotModel& robot, RestParams params)
    : lcm_(std::make_unique<lcm::LCM>(lcm_url)), pub_(std::make_unique<lcm::LCM>(lcm_url)), params_(params) {
  if (!lcm_->good() || !pub_->good()) throw std::runtime_error("gap-soak: cannot open LCM on " + lcm_url);
  for (const auto& j : robot.joints()) limits_.push_back(j.limits);
  // No queue limit: LCM's default of 30 messages per subscription loses bursts (a thawed
  // publisher's backlog), and this listener must see everything the stack sends.
  lcm_->subscribe(".*", &Monitor::on_message, this)->setQueueCapacity(0);
}

Monitor::~Monitor() { stop(); }

void Monitor::start() {
  running_ = true;
  thread_ = std::thread([this] {
    while (running_) lcm_->handleTimeout(100);
  });
}

void Monitor::stop() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
}

void Monitor::inject(const Garbage& g) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    injected_.insert(message_hash(g.channel, g.bytes.data(), g.bytes.size()));
    ++injected_by_kind_[g.kind];
    ++injected_by_channel_[g.channel];
  }
  pub_->publish(g.channel, g.bytes.data(), static_cast<unsigned>(g.bytes.size()));
}

Templates Monitor::templates() {
  std::lock_guard<std::mutex> lock(mutex_);
  return templates_;
}

bool Monitor::injected(uint64_t hash) {
  std::lock_guard<std::mutex> lock(mutex_);
  return injected_.count(hash) != 0;
}

Monitor::Ages Monitor::ages() {
  std::lock_guard<std::mutex> lock(mutex_);
  const int64_t now = gap::monotonic_us();
  Ages a;
  if (last_state_wall_ > 0) a.state = static_cast<double>(now - last_state_wall_) * 1e-6;
  if (last_command_wall_ > 0) a.command = static_cast<double>(now - last_command_wall_) * 1e-6;
  if (last_chunk_wall_ > 0) a.chunk = static_cast<double>(now - last_chunk_wall_) * 1e-6;
  return a;
}

void Monitor::source_down(const std::string& source, const std::string& fault, bool restarts) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (check_) finish_check_locked("superseded");
  if (last_state_utime_ < 0) return;
  check_ = std::make_unique<RestCheck>();
  ++checks_started_;
  RestCheck& c = *check_;
  c.source = source;
  c.fault = fault;
  c.restarts = restarts;
  c.session = templates_.have_chunk ? templates_.chunk.session : 0;
  c.command_seq = templates_.have_command ? templates_.command.seq : -1;
  c.down_s = static_cast<double>(last_state_utime_) * 1e-6;
  // The servo follows the last chunk until its end (minus chunk.expiry_margin_ms) or until its
  // source timeout after the chunk arrived, whichever is first; without the servo, gap-sim
  // holds after its own command timeout. Rest counts from then; the deadline runs from the death.
  c.expiry_s = source == "expert" ? std::max(c.down_s, servo_stop_s(last_chunk_end_s_, last_chunk_arrival_s_)) : c.down_s;
  c.deadline_s = (source == "expert" && params_.source_timeout_s <= 0 ? c.expiry_s : c.down_s) + params_.deadline_s;
}

double Monitor::servo_stop_s(double chunk_end_s, double arrival_s) const noexcept {
  const double end = chunk_end_s - params_.expiry_margin_s;
  return params_.source_timeout_s > 0 ? std::min(end, arrival_s + params_.source_timeout_s) : end;
}

void Monitor::set_quiet(bool quiet) {
  std::lock_guard<std::mutex> lock(mutex_);
  quiet_ = quiet;
}

void Monitor::source_up() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (check_) check_->up = true;
}

void Monitor::add_violation(const std::string& kind, nlohmann::json detail) {
  std::lock_guard<std::mutex> lock(mutex_);
  violation_locked(kind, std::move(detail));
}

size_t Monitor::violations() {
  std::lock_guard<std::mutex> lock(mutex_);
  return violation_count_;
}

void Monitor::violation_locked(const std::string& kind, nlohmann::json detail) {
  ++violation_count_;
  ++violations_by_kind_[kind];
  if (violation_details_.size() < kMaxDetails) {
    detail["kind"] = kind;
    violation_details_.push_back(std::move(detail));
  }
}

void Monitor::finish_check_locked(const std::string& outcome) {
  ++check_outcomes_[outcome];
  check_.reset();
}

void Monitor::feed(const std::string& channel, const void* data, size_t size) {
  lcm::ReceiveBuffer rb{};
  rb.data = const_cast<void*>(data);
  rb.data_size = static_cast<uint32_t>(size);
  rb.recv_utime = gap::monotonic_us();
  on_message(&rb, channel);
}

void Monitor::on_message(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
  const auto* data = static_cast<const uint8_t*>(rbuf->data);
  const size_t size = rbuf->data_size;
  const uint64_t hash = message_hash(channel, data, size);
  const int64_t now = gap::monotonic_us();
  std::lock_guard<std::mutex> lock(mutex_);
  ChannelStats& st = channels_[channel];
  if (injected_.count(hash) != 0) {
    ++st.injected_seen;
    return;
  }
  ++st.received;
  const int64_t seq = message_seq(channel, data, size);
  if (seq >= 0) st.seq.add(seq);
  using namespace gap::channels;
  if (channel == kArmState) {
    gap::arm_state_t s;
    if (!decode(rbuf, &s)) {
      ++st.undecodable;
      return;
    }
    on_state(s, now);
  } else if (channel == kArmCommand) {
    gap::arm_command_t c;
    if (!decode(rbuf, &c)) {
      ++st.undecodable;
      violation_locked("command_undecodable", {{"bytes", size}});
      return;
    }
    last_command_wall_ = now;
    templates_.command = c;
    templates_.have_command = true;
    on_command(c);
  } else if (channel == kPolicyAction) {
    gap::action_chunk_t c;
    if (!decode(rbuf, &c)) {
      ++st.undecodable;
      return;
    }
    on_chunk(c, now);
  } else if (channel == kSimTask) {
    gap::sim_task_t t;
    if (decode(rbuf, &t)) {
      templates_.task = t;
      templates_.have_task = true;
    } else {
      ++st.undecodable;
    }
  }
}

void Monitor::on_state(const gap::arm_state_t& s, int64_t now) {
  if (last_state_wall_ > 0) {
    const double gap = static_cast<double>(now - last_state_wall_) * 1e-6;
    max_state_gap_wall_s_ = std::max(max_state_gap_wall_s_, gap);
    if (quiet_) {
      max_quiet_state_gap_wall_s_ = std::max(max_quiet_state_gap_wall_s_, gap);
      if (gap > 0.02) ++quiet_stalls_;
    }
  }
  last_state_wall_ = now;
  templates_.state = s;
  templates_.have_state = true;
  const bool jumped = last_state_utime_ >= 0 && (s.utime < last_state_utime_ ||
                                                 static_cast<double>(s.utime - last_state_utime_) * 1e-6 > params_.reset_gap_s);
  last_state_utime_ = s.utime;
  if (!check_) return;
  RestCheck& c = *check_;
  const double t = static_cast<double>(s.utime) * 1e-6;
  if (jumped) {
    // A reset or restarted sim: the servo re-synchronises and drops its chunks; start over.
    ++c.resets;
    c.down_s = c.expiry_s = t;
    c.deadline_s = t + params_.deadline_s;
    c.at_rest = false;
    c.candidate_s = -1;
    return;
  }
  if (static_cast<int>(s.dq.size()) != s.num_joints || !all_finite(s.dq)) return;  // not a real state: the servo holds on it
  const double v = max_abs(s.dq);
  if (!c.at_rest) {
    c.max_dq_waiting = std::max(c.max_dq_waiting, v);
    if (v > params_.rest_velocity) {
      c.candidate_s = -1;
    } else if (c.candidate_s < 0 && t >= c.expiry_s + params_.stop_slack_s) {
      // Not before the servo has let go of the last chunk: a pause inside it is not rest.
      c.candidate_s = t;
      c.candidate_cmd = last_cmd_q_;
      c.candidate_q = s.q;
    }
    if (c.candidate_s >= 0 && c.candidate_s <= c.deadline_s && t - c.candidate_s >= params_.window_s) {
      c.at_rest = true;
      c.rest_s = c.candidate_s;
      c.rest_q = c.candidate_q;
      const double after_down = c.rest_s - c.down_s;
      max_rest_after_down_s_ = std::max(max_rest_after_down_s_, after_down);
      max_rest_after_expiry_s_ = std::max(max_rest_after_expiry_s_, c.rest_s - c.expiry_s);
      rest_after_down_s_.push_back(after_down);
    } else if (t > c.deadline_s && (c.candidate_s < 0 || c.candidate_s > c.deadline_s)) {
      violation_locked("not_at_rest", {{"source", c.source}, {"fault", c.fault}, {"down_s", c.down_s},
                                       {"chunk_expiry_s", c.expiry_s}, {"deadline_s", c.deadline_s},
                                       {"state_utime", s.utime}, {"state_seq", s.seq}, {"max_abs_dq", v},
                                       {"max_abs_dq_since_down", c.max_dq_waiting}});
      finish_check_locked("violation");
    }
  } else if (v > params_.motion_velocity) {
    violation_locked("motion_without_fresh_chunk", {{"source", c.source}, {"fault", c.fault}, {"rest_s", c.rest_s},
                                                    {"state_utime", s.utime}, {"state_seq", s.seq}, {"max_abs_dq", v}});
    finish_check_locked("violation");
  }
}

void Monitor::on_command(const gap::arm_command_t& c) {
  ++commands_checked_;
  auto bad = [&](const char* what, int joint, double value, double limit) {
    ++command_violations_;
    violation_locked("command_limit", {{"what", what}, {"joint", joint}, {"value", std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(std::to_string(value))},
                                       {"limit", limit}, {"seq", c.seq}, {"utime", c.utime}, {"state_seq", c.state_seq}});
  };
  const int n = static_cast<int>(limits_.size());
  const auto sz = static_cast<size_t>(n);
  if (c.num_joints != n || c.q.size() != sz || c.dq.size() != sz || c.tau.size() != sz || c.kp.size() != sz || c.kd.size() != sz) {
    bad("size", -1, c.num_joints, n);
    return;
  }
  if (c.mode < gap::arm_command_t::MODE_POSITION || c.mode > gap::arm_command_t::MODE_DAMPING) bad("mode", -1, c.mode, 4);
  constexpr double kTol = 1e-9;
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<size_t>(i);
    const JointLimits& l = limits_[k];
    if (!std::isfinite(c.q[k]) || c.q[k] < l.lower - kTol || c.q[k] > l.upper + kTol) bad("q", i, c.q[k], c.q[k] < l.lower ? l.lower : l.upper);
    if (!std::isfinite(c.dq[k]) || std::abs(c.dq[k]) > l.velocity * (1 + kTol)) bad("dq", i, c.dq[k], l.velocity);
    if (!std::isfinite(c.tau[k]) || std::abs(c.tau[k]) > l.effort * (1 + kTol)) bad("tau", i, c.tau[k], l.effort);
    if (!std::isfinite(c.kp[k]) || c.kp[k] < 0) bad("kp", i, c.kp[k], 0);
    if (!std::isfinite(c.kd[k]) || c.kd[k] < 0) bad("kd", i, c.kd[k], 0);
  }
  if (!std::isfinite(c.gripper) || c.gripper < -kTol || c.gripper > 1 + kTol) bad("gripper", -1, c.gripper, 1);
  const bool positional = c.mode == gap::arm_command_t::MODE_POSITION || c.mode == gap::arm_command_t::MODE_IMPEDANCE;
  if (check_ && check_->restarts && check_->source == "servo" && c.seq <= check_->command_seq) {
    check_->up = true;  // a new gap-servo (its seq starts again): the next chunk is fresh
  }
  if (check_ && all_finite(c.q) && all_finite(c.dq)) {
    RestCheck& r = *check_;
    const double v = max_abs(c.dq);
    if (!r.at_rest) {
      if (r.candidate_s >= 0) {
        if (r.candidate_cmd.empty() && positional) r.candidate_cmd = c.q;
        if (v > params_.rest_velocity || (positional && max_diff(c.q, r.candidate_cmd) > params_.rest_drift)) r.candidate_s = -1;
      }
    } else {
      // Against the measured joints at rest, not the last command before: a dead servo's
      // last command is not where gap-sim holds the arm, and a new servo starts from the measurement.
      const double drift = positional ? max_diff(c.q, r.rest_q) : 0.0;
      if (v > params_.motion_velocity || drift > params_.motion_drift) {
        violation_locked("commanded_motion_without_fresh_chunk",
                         {{"source", r.source}, {"fault", r.fault}, {"rest_s", r.rest_s}, {"command_utime", c.utime},
                          {"command_seq", c.seq}, {"max_abs_dq", v}, {"q_drift", drift}});
        finish_check_locked("violation");
      }
    }
  }
  if (positional) last_cmd_q_ = c.q;
}

void Monitor::on_chunk(const gap::action_chunk_t& c, int64_t now) {
  last_chunk_wall_ = now;
  templates_.chunk = c;
  templates_.have_chunk = true;
  if (!(c.dt > 0) || c.horizon <= 0) return;
  const double end_s = static_cast<double>(c.obs_utime) * 1e-6 + c.horizon * c.dt;
  last_chunk_end_s_ = end_s;
  last_chunk_arrival_s_ = static_cast<double>(last_state_utime_) * 1e-6;
  if (!check_) return;
  RestCheck& r = *check_;
  // A new gap-expert shows itself by a new session: its first chunk is fresh, whenever
  // gap-launch's "started" line reaches gap-soak.
  if (r.restarts && r.source == "expert" && c.session != r.session) r.up = true;
  if (!r.up) {
    // Published before the source stopped (still in flight): the servo may execute it too.
    const double arrival_s = last_chunk_arrival_s_;
    const double stop_s = servo_stop_s(end_s, arrival_s);
    if (r.source == "expert" && r.resets == 0 && stop_s > r.expiry_s) {
      r.expiry_s = stop_s;
      r.deadline_s = std::max(r.deadline_s, (params_.source_timeout_s > 0 ? arrival_s : stop_s) + params_.deadline_s);
      ++r.chunks_in_flight;
    }
    return;
  }
  finish_check_locked(r.at_rest ? "passed" : "fresh_chunk_before_rest");
}

nlohmann::json Monitor::report() {
  std::lock_guard<std::mutex> lock(mutex_);
  nlohmann::json j;
  nlohmann::json ch = nlohmann::json::object();
  for (const auto& [name, s] : channels_) {
    ch[name] = {{"received", s.received}, {"injected_seen", s.injected_seen}, {"undecodable", s.undecodable},
                {"seq_runs", s.seq.runs}, {"seq_missing", s.seq.missing}};
  }
  j["listener_channels"] = ch;
  uint64_t injected_total = 0;
  for (const auto& [k, n] : injected_by_kind_) injected_total += n;
  j["injected"] = {{"total", injected_total}, {"by_kind", injected_by_kind_}, {"by_channel", injected_by_channel_}};
  j["commands_checked"] = commands_checked_;
  j["command_limit_violations"] = command_violations_;
  std::vector<double> sorted = rest_after_down_s_;
  std::sort(sorted.begin(), sorted.end());
  auto outcomes = check_outcomes_;
  if (check_) ++outcomes["open_at_end"];
  j["rest_checks"] = {{"started", checks_started_},
                      {"outcomes", outcomes},
                      {"rest_after_down_s_median", sorted.empty() ? 0.0 : sorted[sorted.size() / 2]},
                      {"rest_after_down_s_max", max_rest_after_down_s_},
                      {"rest_after_chunk_expiry_s_max", max_rest_after_expiry_s_},
                      {"params", {{"deadline_s", params_.deadline_s}, {"window_s", params_.window_s},
                                  {"rest_velocity", params_.rest_velocity}, {"rest_drift", params_.rest_drift},
                                  {"motion_velocity", params_.motion_velocity}, {"motion_drift", params_.motion_drift},
                                  {"expiry_margin_s", params_.expiry_margin_s},
                                  {"source_timeout_s", params_.source_timeout_s}, {"stop_slack_s", params_.stop_slack_s}}}};
  j["listener_max_arm_state_gap_wall_s"] = max_state_gap_wall_s_;
  // Between faults the stack is whole: a long ARM_STATE silence there is the machine stalling.
  j["stalls_between_faults"] = {{"max_arm_state_gap_wall_s", max_quiet_state_gap_wall_s_}, {"gaps_over_20ms", quiet_stalls_}};
  j["violations"] = {{"count", violation_count_}, {"by_kind", violations_by_kind_}, {"details", violation_details_}};
  return j;
}

}  // namespace gap::soak
