#include "gap/monitor/decode.hpp"

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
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

#include <array>
#include <iterator>
#include <vector>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace gap::monitor {

namespace {

// One field setter per type (written from lcmtypes/*.lcm; test_monitor_decode checks that
// every type there is here with every field). nlohmann::json sorts the keys.
void fields(const gap::action_chunk_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["obs_utime"] = m.obs_utime;
  (*j)["session"] = m.session;
  (*j)["source"] = m.source;
  (*j)["dt"] = m.dt;
  (*j)["horizon"] = m.horizon;
  (*j)["kind"] = m.kind;
  (*j)["position"] = m.position;
  (*j)["orientation"] = m.orientation;
  (*j)["gripper"] = m.gripper;
  (*j)["num_joints"] = m.num_joints;
  (*j)["joint_q"] = m.joint_q;
}
void fields(const gap::arm_command_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["state_seq"] = m.state_seq;
  (*j)["mode"] = m.mode;
  (*j)["num_joints"] = m.num_joints;
  (*j)["q"] = m.q;
  (*j)["dq"] = m.dq;
  (*j)["tau"] = m.tau;
  (*j)["kp"] = m.kp;
  (*j)["kd"] = m.kd;
  (*j)["gripper"] = m.gripper;
}
void fields(const gap::arm_state_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["command_seq"] = m.command_seq;
  (*j)["num_joints"] = m.num_joints;
  (*j)["q"] = m.q;
  (*j)["dq"] = m.dq;
  (*j)["tau"] = m.tau;
  (*j)["ee_position"] = std::vector<double>(std::begin(m.ee_position), std::end(m.ee_position));  // a C array
  (*j)["ee_orientation"] = std::vector<double>(std::begin(m.ee_orientation), std::end(m.ee_orientation));  // a C array
  (*j)["gripper"] = m.gripper;
  (*j)["fault_flags"] = m.fault_flags;
}
void fields(const gap::camera_status_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["camera"] = m.camera;
  (*j)["channel"] = m.channel;
  (*j)["source"] = m.source;
  (*j)["state"] = m.state;
  (*j)["stamp_source"] = m.stamp_source;
  (*j)["width"] = m.width;
  (*j)["height"] = m.height;
  (*j)["target_hz"] = m.target_hz;
  (*j)["rate_hz"] = m.rate_hz;
  (*j)["age_ms_mean"] = m.age_ms_mean;
  (*j)["age_ms_p99"] = m.age_ms_p99;
  (*j)["age_ms_max"] = m.age_ms_max;
  (*j)["frames_captured"] = m.frames_captured;
  (*j)["published"] = m.published;
  (*j)["dropped_stale"] = m.dropped_stale;
  (*j)["read_failures"] = m.read_failures;
  (*j)["reopen_count"] = m.reopen_count;
  (*j)["open_failures"] = m.open_failures;
  (*j)["last_error"] = m.last_error;
  (*j)["last_error_utime"] = m.last_error_utime;
}
void fields(const gap::driver_status_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["driver"] = m.driver;
  (*j)["bus"] = m.bus;
  (*j)["state"] = m.state;
  (*j)["fault_flags"] = m.fault_flags;
  (*j)["cycle_hz"] = m.cycle_hz;
  (*j)["cycle_us_mean"] = m.cycle_us_mean;
  (*j)["cycle_us_p99"] = m.cycle_us_p99;
  (*j)["cycle_us_max"] = m.cycle_us_max;
  (*j)["cycles"] = m.cycles;
  (*j)["tx_frames"] = m.tx_frames;
  (*j)["rx_frames"] = m.rx_frames;
  (*j)["missing_replies"] = m.missing_replies;
  (*j)["crc_errors"] = m.crc_errors;
  (*j)["retries"] = m.retries;
  (*j)["error_frames"] = m.error_frames;
  (*j)["commands_clamped"] = m.commands_clamped;
  (*j)["commands_expired"] = m.commands_expired;
  (*j)["num_motors"] = m.num_motors;
  (*j)["motor_error"] = m.motor_error;
  (*j)["motor_missing"] = m.motor_missing;
  (*j)["motor_temperature"] = m.motor_temperature;
}
void fields(const gap::episode_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["event"] = m.event;
  (*j)["episode"] = m.episode;
  (*j)["task"] = m.task;
  (*j)["seed"] = m.seed;
  (*j)["placement"] = m.placement;
  (*j)["perturbation"] = m.perturbation;
  (*j)["success"] = m.success;
  (*j)["duration_s"] = m.duration_s;
  (*j)["steps"] = m.steps;
}
void fields(const gap::estop_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["engage"] = m.engage;
  (*j)["source"] = m.source;
  (*j)["reason"] = m.reason;
}
void fields(const gap::expert_phase_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["task"] = m.task;
  (*j)["phase_index"] = m.phase_index;
  (*j)["phase_name"] = m.phase_name;
}
void fields(const gap::image_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["camera"] = m.camera;
  (*j)["width"] = m.width;
  (*j)["height"] = m.height;
  (*j)["row_stride"] = m.row_stride;
  (*j)["pixel_format"] = m.pixel_format;
  (*j)["size"] = m.size;
  (*j)["data"] = nlohmann::json{{"bytes", m.data.size()}};  // a summary: images are large
}
void fields(const gap::infer_status_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["model_id"] = m.model_id;
  (*j)["device"] = m.device;
  (*j)["ticks"] = m.ticks;
  (*j)["published"] = m.published;
  (*j)["skipped_missing"] = m.skipped_missing;
  (*j)["skipped_stale"] = m.skipped_stale;
  (*j)["skipped_overrun"] = m.skipped_overrun;
  (*j)["decode_failures"] = m.decode_failures;
  (*j)["latency_ms_mean"] = m.latency_ms_mean;
  (*j)["latency_ms_p99"] = m.latency_ms_p99;
  (*j)["latency_ms_max"] = m.latency_ms_max;
  (*j)["rho"] = m.rho;
}
void fields(const gap::phase_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["obs_utime"] = m.obs_utime;
  (*j)["rho"] = m.rho;
  (*j)["model_id"] = m.model_id;
}
void fields(const gap::servo_status_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["state"] = m.state;
  (*j)["fault_flags"] = m.fault_flags;
  (*j)["ticks"] = m.ticks;
  (*j)["compute_us_mean"] = m.compute_us_mean;
  (*j)["compute_us_p99"] = m.compute_us_p99;
  (*j)["compute_us_max"] = m.compute_us_max;
  (*j)["period_us_mean"] = m.period_us_mean;
  (*j)["period_us_p99"] = m.period_us_p99;
  (*j)["period_us_max"] = m.period_us_max;
  (*j)["overruns"] = m.overruns;
  (*j)["state_timeouts"] = m.state_timeouts;
  (*j)["chunks_received"] = m.chunks_received;
  (*j)["chunks_rejected"] = m.chunks_rejected;
  (*j)["chunks_dropped"] = m.chunks_dropped;
  (*j)["steps_dropped"] = m.steps_dropped;
  (*j)["commands_clamped"] = m.commands_clamped;
  (*j)["cartesian_limited"] = m.cartesian_limited;
  (*j)["position_brakes"] = m.position_brakes;
  (*j)["tracking_error_m"] = m.tracking_error_m;
  (*j)["tracking_error_rad"] = m.tracking_error_rad;
  (*j)["ik_residual"] = m.ik_residual;
}
void fields(const gap::sim_control_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["command"] = m.command;
  (*j)["task"] = m.task;
  (*j)["seed"] = m.seed;
  (*j)["placement"] = m.placement;
  (*j)["perturbation"] = m.perturbation;
}
void fields(const gap::sim_task_t& m, nlohmann::json* j) {
  (*j)["utime"] = m.utime;
  (*j)["seq"] = m.seq;
  (*j)["task"] = m.task;
  (*j)["seed"] = m.seed;
  (*j)["placement"] = m.placement;
  (*j)["elapsed_s"] = m.elapsed_s;
  (*j)["time_limit_s"] = m.time_limit_s;
  (*j)["success"] = m.success;
  (*j)["num_objects"] = m.num_objects;
  (*j)["object_name"] = m.object_name;
  (*j)["object_position"] = m.object_position;
  (*j)["object_orientation"] = m.object_orientation;
}

struct Entry {
  const char* name;
  int64_t hash;
  DecodeStatus (*decode)(const void* data, int size, nlohmann::json* out);
};

template <class T>
DecodeStatus decode_as(const void* data, int size, nlohmann::json* out) {
  T m{};
  if (m.decode(data, 0, size) != size) return DecodeStatus::kFailed;
  *out = nlohmann::json::object();
  fields(m, out);
  return DecodeStatus::kOk;
}

template <class T>
Entry entry() {
  return Entry{T::getTypeName(), T::getHash(), &decode_as<T>};
}

const std::array<Entry, 14>& registry() {
  static const std::array<Entry, 14> kTypes = {
    entry<gap::action_chunk_t>(),
    entry<gap::arm_command_t>(),
    entry<gap::arm_state_t>(),
    entry<gap::camera_status_t>(),
    entry<gap::driver_status_t>(),
    entry<gap::episode_t>(),
    entry<gap::estop_t>(),
    entry<gap::expert_phase_t>(),
    entry<gap::image_t>(),
    entry<gap::infer_status_t>(),
    entry<gap::phase_t>(),
    entry<gap::servo_status_t>(),
    entry<gap::sim_control_t>(),
    entry<gap::sim_task_t>()
  };
  return kTypes;
}

uint64_t be64(const unsigned char* p) noexcept {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | p[i];
  return v;
}

const Entry* find(const void* data, int size) noexcept {
  if (data == nullptr || size < 8) return nullptr;
  const auto hash = static_cast<int64_t>(be64(static_cast<const unsigned char*>(data)));
  for (const auto& e : registry())
    if (e.hash == hash) return &e;
  return nullptr;
}

}  // namespace

const char* type_name_of(const void* data, int size) noexcept {
  const Entry* e = find(data, size);
  return e != nullptr ? e->name : nullptr;
}

std::vector<std::string> known_type_names() {
  std::vector<std::string> names;
  for (const auto& e : registry()) names.emplace_back(e.name);
  return names;
}

std::string fingerprint_hex(const void* data, int size) {
  if (data == nullptr || size < 8) return "";
  char text[17];
  std::snprintf(text, sizeof text, "%016llx",
                static_cast<unsigned long long>(be64(static_cast<const unsigned char*>(data))));
  return text;
}

bool peek_seq(const void* data, int size, int64_t* seq) noexcept {
  if (find(data, size) == nullptr || size < 24) return false;
  *seq = static_cast<int64_t>(be64(static_cast<const unsigned char*>(data) + 16));
  return true;
}

DecodeStatus decode_to_json(const void* data, int size, nlohmann::json* out) {
  const Entry* e = find(data, size);
  if (e == nullptr) return DecodeStatus::kUnknownType;
  return e->decode(data, size, out);
}

namespace {

std::string scalar_text(const nlohmann::json& v) {
  if (v.is_number_float()) {
    const double d = v.get<double>();
    char text[32];
    std::snprintf(text, sizeof text, "%.6g", d);
    return text;
  }
  if (v.is_null()) return "nan";  // nlohmann writes NaN / Inf doubles as null
  return v.dump();
}

std::string inline_text(const nlohmann::json& v) {
  if (!v.is_array()) return scalar_text(v);
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) {
    if (i > 0) s += ", ";
    s += inline_text(v[i]);
  }
  return s + "]";
}

}  // namespace

std::string json_to_text(const nlohmann::json& message, int indent) {
  std::ostringstream os;
  const std::string pad(static_cast<size_t>(indent), ' ');
  if (!message.is_object()) return pad + inline_text(message) + "\n";
  for (auto it = message.begin(); it != message.end(); ++it) {
    if (it.value().is_object()) {
      os << pad << it.key() << ":\n" << json_to_text(it.value(), indent + 2);
    } else {
      os << pad << it.key() << ": " << inline_text(it.value()) << "\n";
    }
  }
  return os.str();
}

}  // namespace gap::monitor
