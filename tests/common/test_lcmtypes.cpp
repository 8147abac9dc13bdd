// Every LCM type round-trips; garbage, truncated and hostile payloads fail decoding cleanly.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/auth_status_t.hpp>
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

#include <cstring>
#include <random>
#include <vector>

namespace {

std::mt19937_64 rng(42);
double rd() { return std::uniform_real_distribution<double>(-10, 10)(rng); }
int64_t ri() { return static_cast<int64_t>(rng() >> 2); }
std::string rs() { return "s" + std::to_string(rng() % 100000); }

void fill(gap::arm_state_t& m) {
  m.utime = ri(); m.seq = ri(); m.command_seq = ri(); m.num_joints = 7;
  for (auto* v : {&m.q, &m.dq, &m.tau}) { v->resize(7); for (auto& x : *v) x = rd(); }
  for (auto& x : m.ee_position) x = rd();
  for (auto& x : m.ee_orientation) x = rd();
  m.gripper = 0.5; m.fault_flags = gap::arm_state_t::FAULT_ESTOP;
}
void fill(gap::arm_command_t& m) {
  m.utime = ri(); m.seq = ri(); m.state_seq = ri(); m.mode = gap::arm_command_t::MODE_IMPEDANCE; m.num_joints = 6;
  for (auto* v : {&m.q, &m.dq, &m.tau, &m.kp, &m.kd}) { v->resize(6); for (auto& x : *v) x = rd(); }
  m.gripper = 0.25;
}
void fill(gap::image_t& m) {
  m.utime = ri(); m.seq = ri(); m.camera = "wrist"; m.width = 4; m.height = 3; m.row_stride = 12;
  m.pixel_format = gap::image_t::FORMAT_RGB8; m.size = 36; m.data.resize(36);
  for (auto& b : m.data) b = static_cast<uint8_t>(rng());
}
void fill(gap::action_chunk_t& m) {
  m.utime = ri(); m.seq = ri(); m.obs_utime = ri(); m.session = ri(); m.source = rs(); m.dt = 0.1;
  m.horizon = 9; m.kind = gap::action_chunk_t::KIND_JOINT; m.num_joints = 6;
  m.position.assign(9, std::vector<double>(3)); m.orientation.assign(9, std::vector<double>(4));
  m.gripper.resize(9); m.joint_q.assign(9, std::vector<double>(6));
  for (auto& r : m.position) for (auto& x : r) x = rd();
  for (auto& r : m.orientation) for (auto& x : r) x = rd();
  for (auto& x : m.gripper) x = rd();
  for (auto& r : m.joint_q) for (auto& x : r) x = rd();
}
void fill(gap::phase_t& m) { m.utime = ri(); m.seq = ri(); m.obs_utime = ri(); m.rho = 0.3; m.model_id = rs(); }
void fill(gap::expert_phase_t& m) { m.utime = ri(); m.seq = ri(); m.task = rs(); m.phase_index = 3; m.phase_name = "grasp"; }
void fill(gap::servo_status_t& m) {
  m.utime = ri(); m.seq = ri(); m.state = gap::servo_status_t::STATE_TRACKING; m.fault_flags = 3; m.ticks = ri();
  m.compute_us_mean = rd(); m.compute_us_p99 = rd(); m.compute_us_max = rd(); m.period_us_mean = rd();
  m.period_us_p99 = rd(); m.period_us_max = rd(); m.overruns = ri(); m.state_timeouts = ri();
  m.chunks_received = ri(); m.chunks_rejected = ri(); m.chunks_dropped = ri(); m.steps_dropped = ri();
  m.commands_clamped = ri(); m.tracking_error_m = rd(); m.tracking_error_rad = rd(); m.ik_residual = rd();
}
void fill(gap::infer_status_t& m) {
  m.utime = ri(); m.seq = ri(); m.model_id = rs(); m.device = "cpu"; m.ticks = ri(); m.published = ri();
  m.skipped_missing = ri(); m.skipped_stale = ri(); m.skipped_overrun = ri(); m.decode_failures = ri();
  m.latency_ms_mean = rd(); m.latency_ms_p99 = rd(); m.latency_ms_max = rd(); m.rho = 0.9;
}
void fill(gap::auth_status_t& m) {
  m.utime = ri(); m.seq = ri(); m.sender = rs(); m.key_id = 7; m.key_reloads = ri(); m.key_reload_failures = ri();
  m.messages_signed = ri(); m.messages_verified = ri(); m.fail_safe_accepted = ri(); m.rejected = ri();
  m.rejected_unsigned = ri(); m.rejected_bad_mac = ri(); m.rejected_unknown_key = ri(); m.rejected_replay = ri();
  m.rejected_stale = ri(); m.rejected_sender = ri();
}
void fill(gap::driver_status_t& m) {
  m.utime = ri(); m.seq = ri(); m.driver = "can"; m.bus = "can0"; m.state = gap::driver_status_t::STATE_ENABLED;
  m.fault_flags = 0; m.cycle_hz = rd(); m.cycle_us_mean = rd(); m.cycle_us_p99 = rd(); m.cycle_us_max = rd();
  m.cycles = ri(); m.tx_frames = ri(); m.rx_frames = ri(); m.missing_replies = ri(); m.crc_errors = ri();
  m.error_frames = ri(); m.commands_clamped = ri(); m.commands_expired = ri(); m.num_motors = 2;
  m.motor_error = {1, 2}; m.motor_missing = {0, 5}; m.motor_temperature = {30.5, 41.0};
}
void fill(gap::episode_t& m) {
  m.utime = ri(); m.seq = ri(); m.event = gap::episode_t::EVENT_STOP; m.episode = ri(); m.task = rs(); m.seed = ri();
  m.placement = "ood"; m.perturbation = "lighting"; m.success = true; m.duration_s = rd(); m.steps = 120;
}
void fill(gap::sim_task_t& m) {
  m.utime = ri(); m.seq = ri(); m.task = rs(); m.seed = ri(); m.placement = "id"; m.elapsed_s = rd();
  m.time_limit_s = 20; m.success = false; m.num_objects = 2; m.object_name = {"cube", "target"};
  m.object_position.assign(2, std::vector<double>(3, rd())); m.object_orientation.assign(2, std::vector<double>(4, rd()));
}
void fill(gap::sim_control_t& m) {
  m.utime = ri(); m.seq = ri(); m.command = gap::sim_control_t::COMMAND_RESET; m.task = rs(); m.seed = ri();
  m.placement = "id"; m.perturbation = "";
}
void fill(gap::estop_t& m) { m.utime = ri(); m.seq = ri(); m.engage = true; m.source = rs(); m.reason = "test"; }

template <class T>
std::vector<uint8_t> encode(const T& m) {
  std::vector<uint8_t> buf(static_cast<size_t>(m.getEncodedSize()));
  REQUIRE(m.encode(buf.data(), 0, static_cast<int>(buf.size())) == static_cast<int>(buf.size()));
  return buf;
}

template <class T>
void check_type() {
  INFO(T::getTypeName());
  T original{};
  fill(original);
  const auto bytes = encode(original);
  T decoded{};
  REQUIRE(decoded.decode(bytes.data(), 0, static_cast<int>(bytes.size())) == static_cast<int>(bytes.size()));
  CHECK(encode(decoded) == bytes);  // every field survived

  // Every truncation fails cleanly.
  for (size_t len = 0; len < bytes.size(); ++len) {
    T t{};
    CHECK(t.decode(bytes.data(), 0, static_cast<int>(len)) < 0);
  }
  // Random garbage never decodes (the fingerprint is checked first) and never crashes.
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<uint8_t> junk(rng() % 512);
    for (auto& b : junk) b = static_cast<uint8_t>(rng());
    T t{};
    CHECK(t.decode(junk.data(), 0, static_cast<int>(junk.size())) < 0);
  }
  // Garbage behind a valid fingerprint: corrupt every 4-byte window of the body with hostile
  // values (negative and huge lengths). decode() must return, never throw or allocate wildly.
  const uint32_t hostile[] = {0xFFFFFFFFu, 0x7FFFFFFFu, 0x80000000u, 0x00FFFFFFu};
  for (size_t off = 8; off + 4 <= bytes.size(); ++off) {
    for (uint32_t h : hostile) {
      auto corrupt = bytes;
      std::memcpy(&corrupt[off], &h, 4);
      T t{};
      int r = 0;
      REQUIRE_NOTHROW(r = t.decode(corrupt.data(), 0, static_cast<int>(corrupt.size())));
      CHECK(r <= static_cast<int>(corrupt.size()));
    }
  }
}

}  // namespace

TEST_CASE("every LCM type round-trips and rejects garbage", "[lcmtypes]") {
  check_type<gap::arm_state_t>();
  check_type<gap::arm_command_t>();
  check_type<gap::image_t>();
  check_type<gap::action_chunk_t>();
  check_type<gap::phase_t>();
  check_type<gap::expert_phase_t>();
  check_type<gap::servo_status_t>();
  check_type<gap::infer_status_t>();
  check_type<gap::driver_status_t>();
  check_type<gap::episode_t>();
  check_type<gap::sim_task_t>();
  check_type<gap::sim_control_t>();
  check_type<gap::estop_t>();
  check_type<gap::auth_status_t>();
}

TEST_CASE("a message of one type does not decode as another", "[lcmtypes]") {
  gap::arm_state_t state{};
  fill(state);
  const auto bytes = encode(state);
  gap::arm_command_t cmd{};
  CHECK(cmd.decode(bytes.data(), 0, static_cast<int>(bytes.size())) < 0);
}
