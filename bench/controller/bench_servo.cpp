// gap-bench servo: per-tick compute time of the servo's full path (chunk bookkeeping,
// reference, differential IK for 6 joints, trajectory, limits), heap allocations per tick,
// the same through the LCM node over memq://, and closed-loop tracking in lockstep with
// gap-sim following the scripted expert's chunk sequence. Prints one JSON object.
// Compute times are CPU work per tick on this (shared, virtualized) machine: read p99 and
// max with that in mind; allocations and tracking errors are exact and deterministic.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <time.h>

#include <algorithm>
#include <cstdio>
#include <new>
#include <optional>
#include <random>
#include <vector>

#include "gap/auth/auth.hpp"
#include "gap/common/app.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/kinematics.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/controller/servo_core.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/sim_node.hpp"
#include "gap/sim_bridge/tasks.hpp"
#include "alloc_counter.hpp"

namespace {

inline int64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}
// CPU time of this thread: excludes time the VM or other tenants took the core away.
inline int64_t cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}

struct Summary {
  double mean = 0, p50 = 0, p99 = 0, p999 = 0, max = 0;
};
Summary summarize(std::vector<double> v) {
  Summary s;
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / static_cast<double>(v.size());
  std::sort(v.begin(), v.end());
  auto at = [&](double q) { return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))]; };
  s.p50 = at(0.50);
  s.p99 = at(0.99);
  s.p999 = at(0.999);
  s.max = v.back();
  return s;
}
nlohmann::json to_json(const Summary& s) {
  return {{"mean", s.mean}, {"p50", s.p50}, {"p99", s.p99}, {"p999", s.p999}, {"max", s.max}};
}
/// p99 of each of `blocks` consecutive blocks: on a shared VM the quietest block shows the
/// code's own cost, the overall p99 includes other tenants' load.
nlohmann::json block_p99(const std::vector<double>& v, int blocks) {
  std::vector<double> out;
  const size_t n = v.size() / static_cast<size_t>(blocks);
  for (int b = 0; b < blocks && n > 0; ++b) {
    std::vector<double> part(v.begin() + static_cast<long>(n * static_cast<size_t>(b)),
                             v.begin() + static_cast<long>(n * static_cast<size_t>(b + 1)));
    out.push_back(summarize(part).p99);
  }
  return out;
}

Eigen::Quaterniond tool_down(double yaw) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())) *
         Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()));
}

gap::action_chunk_t moving_chunk(int64_t obs, int64_t seq, double phase) {
  gap::action_chunk_t c;
  c.utime = obs;
  c.seq = seq;
  c.obs_utime = obs;
  c.session = 1;
  c.source = "bench";
  c.dt = 0.1;
  c.horizon = 9;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  c.num_joints = 0;
  for (int i = 0; i < 9; ++i) {
    const double t = phase + 0.1 * (i + 1);
    // A circle in a tilted plane with yaw: every IK row is busy.
    const Eigen::Vector3d p(0.40 + 0.08 * std::cos(t), 0.08 * std::sin(t), 0.25 + 0.04 * std::sin(0.5 * t));
    const Eigen::Quaterniond q = tool_down(0.3 * std::sin(0.7 * t));
    c.position.push_back({p.x(), p.y(), p.z()});
    c.orientation.push_back({q.w(), q.x(), q.y(), q.z()});
    c.gripper.push_back(0.5 + 0.5 * std::sin(t));
  }
  return c;
}

/// "Go there" chunks to a random pose anywhere in the workspace box with a random
/// orientation (also flipped): every one asks for a teleport the limits must absorb.
gap::action_chunk_t teleport_chunk(int64_t seq, std::mt19937* rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::Vector3d p(0.1 + 0.6 * u(*rng), -0.45 + 0.9 * u(*rng), 0.01 + 0.64 * u(*rng));
  const Eigen::Quaterniond q = Eigen::Quaterniond::UnitRandom();
  gap::action_chunk_t c = moving_chunk(0, seq, 0.0);
  for (int i = 0; i < c.horizon; ++i) {
    c.position[static_cast<size_t>(i)] = {p.x(), p.y(), p.z()};
    c.orientation[static_cast<size_t>(i)] = {q.w(), q.x(), q.y(), q.z()};
  }
  return c;
}

// [ticks] after a joint braked for a position limit, the tool rates are recorded apart: the
// brake leaves accelerations above the tool limits that take up to A / J (~20 ms) to decay.
constexpr int kBrakeWindow = 20;
// [ticks] the same for the tool speed: a brake that pushed the twist out takes the guard's
// synchronised slow-down this long to bring it back.
constexpr int kBrakeSpeedWindow = 200;

/// The commanded tool twist J(q) dq against the Cartesian limits, tick by tick: the worst
/// speed over the limits, and the peak acceleration and jerk by finite differences (ms
/// ticks). Rates within a window of a position-limit brake are recorded apart: joint limits
/// come first. Fixed-size storage: no allocation per tick.
class ToolRates {
 public:
  explicit ToolRates(const gap::RobotModel& robot) : robot_(robot), kin_(robot) {}

  void observe(int k, const gap::arm_command_t& cmd, int num_joints, uint32_t limit_flags) {
    gap::JointVector q(num_joints), dq(num_joints);
    for (int i = 0; i < num_joints; ++i) {
      q[i] = cmd.q[static_cast<size_t>(i)];
      dq[i] = cmd.dq[static_cast<size_t>(i)];
    }
    gap::Jacobian jac;
    kin_.jacobian(q, &jac, nullptr);
    const Eigen::Matrix<double, 6, 1> tw = jac * dq;
    const double lin = tw.head<3>().norm() / robot_.cartesian().max_linear_velocity;
    const double ang = tw.tail<3>().norm() / robot_.cartesian().max_angular_velocity;
    worst_lin_ = std::max(worst_lin_, lin);
    worst_ang_ = std::max(worst_ang_, ang);
    const bool braking = (limit_flags & gap::controller::kLimitPosition) != 0;
    since_brake_speed_ = braking ? 0 : since_brake_speed_ + 1;
    if (since_brake_speed_ >= kBrakeSpeedWindow) {
      worst_lin_free_ = std::max(worst_lin_free_, lin);
      worst_ang_free_ = std::max(worst_ang_free_, ang);
    }
    since_brake_ = braking ? 0 : since_brake_ + 1;
    const int b = since_brake_ < kBrakeWindow ? 1 : 0;
    const Eigen::Matrix<double, 6, 1> acc = (tw - prev_tw_) / 1e-3;
    if (k >= 1) {
      peak_acc_[b][0] = std::max(peak_acc_[b][0], acc.head<3>().norm());
      peak_acc_[b][1] = std::max(peak_acc_[b][1], acc.tail<3>().norm());
    }
    if (k >= 2) {
      const Eigen::Matrix<double, 6, 1> jerk = (acc - prev_acc_) / 1e-3;
      peak_jerk_[b][0] = std::max(peak_jerk_[b][0], jerk.head<3>().norm());
      peak_jerk_[b][1] = std::max(peak_jerk_[b][1], jerk.tail<3>().norm());
    }
    prev_tw_ = tw;
    prev_acc_ = acc;
  }

  nlohmann::json speed_json() const {
    return {{"linear", worst_lin_}, {"angular", worst_ang_},
            {"not_within_200ms_of_a_position_brake", {{"linear", worst_lin_free_}, {"angular", worst_ang_free_}}}};
  }
  nlohmann::json acceleration_json() const {
    return {{"linear_m_s2", peak_acc_[0][0]}, {"angular_rad_s2", peak_acc_[0][1]},
            {"while_position_braking", {{"linear_m_s2", peak_acc_[1][0]}, {"angular_rad_s2", peak_acc_[1][1]}}}};
  }
  nlohmann::json jerk_json() const {
    return {{"linear_m_s3", peak_jerk_[0][0]}, {"angular_rad_s3", peak_jerk_[0][1]},
            {"while_position_braking", {{"linear_m_s3", peak_jerk_[1][0]}, {"angular_rad_s3", peak_jerk_[1][1]}}}};
  }

 private:
  const gap::RobotModel& robot_;
  gap::Kinematics kin_;
  double worst_lin_ = 0.0, worst_ang_ = 0.0, worst_lin_free_ = 0.0, worst_ang_free_ = 0.0;
  double peak_acc_[2][2] = {{0.0, 0.0}, {0.0, 0.0}}, peak_jerk_[2][2] = {{0.0, 0.0}, {0.0, 0.0}};
  int since_brake_ = 1000, since_brake_speed_ = 1000;
  Eigen::Matrix<double, 6, 1> prev_tw_ = Eigen::Matrix<double, 6, 1>::Zero(), prev_acc_ = prev_tw_;
};

/// A resting arm at the origin, as ServoCore's first state.
gap::arm_state_t initial_state(const gap::RobotModel& robot) {
  gap::arm_state_t st{};
  st.num_joints = robot.num_joints();
  st.q.assign(static_cast<size_t>(st.num_joints), 0.0);
  st.dq.assign(static_cast<size_t>(st.num_joints), 0.0);
  st.tau.assign(static_cast<size_t>(st.num_joints), 0.0);
  st.utime = 1000000;
  st.gripper = 1.0;
  st.ee_orientation[0] = 1.0;
  return st;
}

/// ServoCore alone: compute time per tick and allocations, following moving EE chunks (or,
/// `hostile`, teleport requests every 100 ms, where CartesianGuard works on most ticks).
nlohmann::json bench_core(const gap::RobotModel& robot, int ticks, bool ensemble, bool hostile = false) {
  gap::controller::ServoConfig cfg;
  cfg.ensemble = ensemble;
  gap::controller::ServoCore core(robot, cfg);
  gap::arm_command_t cmd;
  core.prepare(&cmd);
  gap::arm_state_t st = initial_state(robot);
  std::vector<gap::action_chunk_t> chunks;
  std::mt19937 rng(7);
  for (int k = 0; k <= ticks / 100; ++k)
    chunks.push_back(hostile ? teleport_chunk(k + 1, &rng) : moving_chunk(0, k + 1, 0.1 * k));
  ToolRates rates(robot);
  std::vector<double> tick_us(static_cast<size_t>(ticks)), tick_cpu_us(static_cast<size_t>(ticks)), chunk_us;
  chunk_us.reserve(chunks.size());
  core.tick(st, &cmd);
  std::optional<gap::testing::AllocationCounter> count(std::in_place);
  for (int k = 0; k < ticks; ++k) {
    if (k % 100 == 0) {
      auto& c = chunks[static_cast<size_t>(k / 100)];
      c.obs_utime = st.utime;
      const int64_t c0 = now_ns();
      core.on_chunk(c);
      chunk_us.push_back(static_cast<double>(now_ns() - c0) * 1e-3);
    }
    st.utime += 1000;
    ++st.seq;
    st.q = cmd.q;  // a perfect arm
    st.dq = cmd.dq;
    const int64_t c0 = cpu_ns();
    const int64_t t0 = now_ns();
    core.tick(st, &cmd);
    const int64_t t1 = now_ns();
    tick_us[static_cast<size_t>(k)] = static_cast<double>(t1 - t0) * 1e-3;
    tick_cpu_us[static_cast<size_t>(k)] = static_cast<double>(cpu_ns() - c0) * 1e-3;
    if (hostile) rates.observe(k, cmd, st.num_joints, core.limit_flags());
  }
  const uint64_t allocs = count->total();
  count.reset();
  const auto& guard = core.cartesian_guard().counters();
  return {{"ticks", ticks},
          {"tick_us", to_json(summarize(tick_us))},
          {"tick_us_p99_per_block", block_p99(tick_us, 10)},
          {"tick_cpu_us", to_json(summarize(tick_cpu_us))},
          {"chunk_us", to_json(summarize(chunk_us))},
          {"allocations", allocs},
          {"allocations_per_tick", static_cast<double>(allocs) / ticks},
          {"state_tracking_at_end", core.state() == gap::servo_status_t::STATE_TRACKING + 0},
          {"commands_clamped", core.counters().commands_clamped},
          {"cartesian_guard_replaced_fraction",
           guard.steps > 0 ? static_cast<double>(guard.interventions) / static_cast<double>(guard.steps) : 0.0},
          {"cartesian_guard_recoveries", guard.recoveries},
          {"tool_speed_max_over_limit", hostile ? rates.speed_json() : nlohmann::json(nullptr)},
          {"tool_acceleration_max", hostile ? rates.acceleration_json() : nlohmann::json(nullptr)},
          {"tool_jerk_max", hostile ? rates.jerk_json() : nlohmann::json(nullptr)}};
}

/// ServoNode over memq: ARM_STATE publish -> handler (decode, tick, encode, publish) per tick.
/// With `auth`, also verification of ARM_STATE and POLICY_ACTION and signing of ARM_COMMAND.
nlohmann::json bench_node(const gap::RobotModel& robot, int ticks,
                          std::shared_ptr<gap::auth::Context> auth = nullptr) {
  gap::LcmNode node("memq://", auth);
  gap::controller::ServoNode servo(node, robot, gap::controller::ServoConfig{});
  gap::Publisher<gap::arm_state_t> state_pub(node, gap::channels::kArmState);
  gap::Publisher<gap::action_chunk_t> chunk_pub(node, gap::channels::kPolicyAction, 16384);
  gap::LatestSubscription<gap::arm_command_t> cmd_sub(node, gap::channels::kArmCommand);
  gap::arm_state_t st{};
  st.num_joints = robot.num_joints();
  st.q.assign(6, 0.0);
  st.dq.assign(6, 0.0);
  st.tau.assign(6, 0.0);
  st.utime = 1000000;
  st.ee_orientation[0] = 1.0;
  gap::action_chunk_t chunk = moving_chunk(0, 0, 0.0);
  std::vector<double> handle_us(static_cast<size_t>(ticks));
  std::optional<gap::testing::AllocationCounter> count;
  for (int k = -2000; k < ticks; ++k) {
    if (k % 100 == 0) {
      chunk = moving_chunk(st.utime, chunk.seq + 1, 0.001 * static_cast<double>(st.utime - 1000000) * 1e-3);
      chunk_pub.publish(&chunk);
      node.handle_pending();
    }
    state_pub.publish(&st);
    if (k == 0) count.emplace();
    const int64_t t0 = now_ns();
    node.handle_pending();  // the servo's ARM_STATE handler: decode, tick, publish
    const int64_t t1 = now_ns();
    if (k >= 0) handle_us[static_cast<size_t>(k)] = static_cast<double>(t1 - t0) * 1e-3;
    node.handle_pending();
    if (const gap::arm_command_t* c = cmd_sub.take()) {
      st.q = c->q;
      st.dq = c->dq;
    }
    st.utime += 1000;
    ++st.seq;
  }
  const uint64_t allocs_new = count->total();
  count.reset();
  if (auth != nullptr && auth->stats().rejected() != 0) throw std::runtime_error("auth bench: messages rejected");
  return {{"ticks", ticks},
          {"auth", auth != nullptr},
          {"handler_us", to_json(summarize(handle_us))},
          {"handler_us_p99_per_block", block_p99(handle_us, 10)},
          {"allocations_incl_lcm_memq", allocs_new},
          {"note", "handler = LCM dispatch + decode + tick + encode + memq publish; LCM's memq provider "
                   "mallocs a copy of every published message (outside gap code)"}};
}

/// Cost of signing and verifying one message (keyed BLAKE2b-256 over channel + payload + trailer,
/// replay table) by message type, and the servo's handler over memq with authentication off and
/// on (ARM_STATE and POLICY_ACTION verified, ARM_COMMAND signed: every tick verifies one message
/// and signs one), in alternating repeats.
nlohmann::json bench_auth(const gap::RobotModel& robot, int ticks) {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto ctx = std::make_shared<gap::auth::Context>(
      gap::auth::Policy::parse("key_file=/unused;status_ms=0;channel.ARM_STATE=*"), keys, "bench");
  nlohmann::json per_message = nlohmann::json::object();
  gap::arm_state_t st = initial_state(robot);
  gap::arm_command_t cmd;
  {
    gap::controller::ServoCore core(robot, gap::controller::ServoConfig{});
    core.prepare(&cmd);
    core.tick(st, &cmd);
  }
  const gap::action_chunk_t chunk = moving_chunk(1000000, 1, 0.0);
  auto measure = [&](const char* name, const auto& msg, const char* channel) {
    const int size = msg.getEncodedSize();
    std::vector<uint8_t> buf(static_cast<size_t>(size) + gap::auth::kTrailerBytes);
    msg.encode(buf.data(), 0, size);
    gap::auth::Signer signer(ctx, channel);
    gap::auth::ChannelRule rule{channel, {"*"}};
    gap::auth::Verifier verifier(ctx, rule);
    const int n = 20000;
    std::vector<double> sign_us, verify_us;
    sign_us.reserve(n);
    verify_us.reserve(n);
    std::optional<gap::testing::AllocationCounter> count(std::in_place);
    for (int i = 0; i < n; ++i) {
      const int64_t t0 = now_ns();
      signer.sign(buf.data(), static_cast<size_t>(size));
      const int64_t t1 = now_ns();
      size_t payload = 0;
      if (verifier.verify(buf.data(), buf.size(), &payload) != gap::auth::Verdict::kOk)
        throw std::runtime_error("auth bench: verification failed");
      const int64_t t2 = now_ns();
      sign_us.push_back(static_cast<double>(t1 - t0) * 1e-3);
      verify_us.push_back(static_cast<double>(t2 - t1) * 1e-3);
    }
    const uint64_t allocs = count->total();
    count.reset();
    per_message[name] = {{"bytes", size + static_cast<int>(gap::auth::kTrailerBytes)},
                         {"sign_us", to_json(summarize(sign_us))},
                         {"verify_us", to_json(summarize(verify_us))},
                         {"allocations", allocs}};
  };
  measure("arm_state_t", st, gap::channels::kArmState);
  measure("arm_command_t", cmd, gap::channels::kArmCommand);
  measure("action_chunk_t", chunk, gap::channels::kPolicyAction);
  // The servo's tick as the real-time path sees it: verify the ARM_STATE datagram, ServoCore
  // tick, encode ARM_COMMAND, sign it; against the same without authentication. Thread CPU
  // time, alternating blocks of 1000 ticks (the machine's load drifts).
  std::vector<double> tick_off, tick_on;
  {
    gap::controller::ServoCore core(robot, gap::controller::ServoConfig{});
    gap::arm_command_t c;
    core.prepare(&c);
    gap::arm_state_t s = initial_state(robot);
    core.tick(s, &c);
    gap::auth::Signer state_signer(ctx, gap::channels::kArmState);  // the sim's side, not timed
    gap::auth::Signer cmd_signer(ctx, gap::channels::kArmCommand);
    gap::auth::ChannelRule rule{gap::channels::kArmState, {"*"}};
    gap::auth::Verifier state_verifier(ctx, rule);
    std::vector<uint8_t> state_buf(4096), cmd_buf(4096);
    std::vector<gap::action_chunk_t> chunks;
    for (int k = 0; k <= ticks / 100; ++k) chunks.push_back(moving_chunk(0, k + 1, 0.1 * k));
    tick_off.reserve(static_cast<size_t>(ticks));
    tick_on.reserve(static_cast<size_t>(ticks));
    for (int k = 0; k < 2 * ticks; ++k) {
      const bool on = (k / 1000) % 2 == 1;
      if (k % 100 == 0) {
        auto& ch = chunks[static_cast<size_t>(k / 100) % chunks.size()];
        ch.obs_utime = s.utime;
        core.on_chunk(ch);
      }
      s.utime += 1000;
      ++s.seq;
      s.q = c.q;
      s.dq = c.dq;
      const int ssize = s.getEncodedSize();
      s.encode(state_buf.data(), 0, ssize);
      if (on) state_signer.sign(state_buf.data(), static_cast<size_t>(ssize));
      const size_t received = static_cast<size_t>(ssize) + (on ? gap::auth::kTrailerBytes : 0);
      const int64_t c0 = cpu_ns();
      size_t payload = received;
      if (on && state_verifier.verify(state_buf.data(), received, &payload) != gap::auth::Verdict::kOk)
        throw std::runtime_error("auth bench: state verification failed");
      core.tick(s, &c);
      const int csize = c.getEncodedSize();
      c.encode(cmd_buf.data(), 0, csize);
      if (on) cmd_signer.sign(cmd_buf.data(), static_cast<size_t>(csize));
      (on ? tick_on : tick_off).push_back(static_cast<double>(cpu_ns() - c0) * 1e-3);
    }
  }
  // Alternating repeats: off, on, off, on, ... (the machine's load drifts).
  std::vector<double> off_p99, on_p99;
  nlohmann::json runs = nlohmann::json::array();
  for (int rep = 0; rep < 3; ++rep) {
    for (bool on : {false, true}) {
      nlohmann::json r = bench_node(robot, ticks, on ? ctx : nullptr);
      (on ? on_p99 : off_p99).push_back(r["handler_us"]["p99"].get<double>());
      runs.push_back({{"auth", on}, {"handler_us", r["handler_us"]}});
    }
  }
  auto best = [](std::vector<double> v) { return *std::min_element(v.begin(), v.end()); };
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  const Summary toff = summarize(tick_off), ton = summarize(tick_on);
  return {{"per_message", per_message},
          {"tick_cpu_us_off", to_json(toff)},
          {"tick_cpu_us_on", to_json(ton)},
          {"tick_cpu_us_on_p99_per_block", block_p99(tick_on, 10)},
          {"tick_p99_added_us", ton.p99 - toff.p99},
          {"node_memq_runs", runs},
          {"handler_us_p99_off", {{"best", best(off_p99)}, {"median", median(off_p99)}}},
          {"handler_us_p99_on", {{"best", best(on_p99)}, {"median", median(on_p99)}}},
          {"note", "on: every tick verifies ARM_STATE and signs ARM_COMMAND; chunks (10 Hz) verified too"}};
}

/// Closed loop with gap-sim and the scripted expert in lockstep; tool error vs the chunk
/// targets (the newest chunk whose steps bracket the time, linear between steps).
nlohmann::json bench_tracking(const gap::RobotModel& robot, const std::string& task, int64_t seed, double max_s) {
  gap::sim_bridge::SimConfig sc;
  sc.task = task;
  sc.seed = seed;
  sc.camera.enabled = false;
  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sc);
  gap::controller::ServoNode servo(node, robot, gap::controller::ServoConfig{});
  gap::sim_bridge::ExpertNode expert(node, gap::sim_bridge::ExpertConfig{});
  // A chunk as recorded: the tool position at its observation, then its steps. Between the
  // observation and step 0 the intended path runs from where the tool was to step 0.
  struct Rec {
    int64_t obs = 0;
    int64_t dt_us = 100000;
    std::vector<Eigen::Vector3d> p;  // [0] = tool at obs_utime, then step i at obs + (i + 1) dt
  };
  std::vector<Rec> recs;
  gap::LatestSubscription<gap::action_chunk_t> chunk_sub(node, gap::channels::kPolicyAction);
  chunk_sub.on_message([&](const gap::action_chunk_t& c) {
    Rec r;
    r.obs = c.obs_utime;
    r.dt_us = static_cast<int64_t>(c.dt * 1e6);
    const gap::arm_state_t& s = sim.last_state();  // lockstep: the state the chunk was computed from
    r.p.emplace_back(s.ee_position[0], s.ee_position[1], s.ee_position[2]);
    for (const auto& row : c.position) r.p.emplace_back(row[0], row[1], row[2]);
    recs.push_back(std::move(r));
  });
  std::vector<double> err_mm, servo_err_mm;
  gap::Kinematics kin(robot);
  Eigen::Vector3d prev_cmd_tool = Eigen::Vector3d::Zero();
  double worst_speed_ratio = 0.0;
  const int64_t ticks = static_cast<int64_t>(max_s * 1000.0);
  bool success = false;
  double success_s = 0.0;
  for (int64_t k = 0; k < ticks; ++k) {
    sim.lockstep_tick();
    const gap::arm_state_t& s = sim.last_state();
    // The servo's own tracking error (SERVO_STATUS.tracking_error_m): commanded vs measured tool.
    servo_err_mm.push_back(servo.core().tracking_error_m() * 1e3);
    {
      gap::JointVector qc(robot.num_joints());
      for (int j = 0; j < robot.num_joints(); ++j) qc[j] = servo.last_command().q[static_cast<size_t>(j)];
      const Eigen::Vector3d tool = kin.forward(qc).translation();
      if (k > 0)
        worst_speed_ratio = std::max(worst_speed_ratio, (tool - prev_cmd_tool).norm() / 1e-3 /
                                                            robot.cartesian().max_linear_velocity);
      prev_cmd_tool = tool;
    }
    const int64_t t = s.utime;
    const Eigen::Vector3d meas(s.ee_position[0], s.ee_position[1], s.ee_position[2]);
    for (auto it = recs.rbegin(); it != recs.rend(); ++it) {
      const int64_t first = it->obs;
      const int64_t last = it->obs + it->dt_us * static_cast<int64_t>(it->p.size() - 1);
      if (t < first || t > last || it->p.size() < 2) continue;
      const size_t i = std::min(it->p.size() - 2, static_cast<size_t>((t - first) / it->dt_us));
      const double f = static_cast<double>(t - first - static_cast<int64_t>(i) * it->dt_us) / static_cast<double>(it->dt_us);
      const Eigen::Vector3d target = it->p[i] + f * (it->p[i + 1] - it->p[i]);
      err_mm.push_back((meas - target).norm() * 1e3);
      break;
    }
    if (sim.world().success()) {
      success = true;
      success_s = static_cast<double>(k) * 1e-3;
      break;
    }
  }
  const Summary e = summarize(err_mm);
  return {{"task", task},
          {"seed", seed},
          {"success", success},
          {"duration_s", success_s},
          {"chunks", recs.size()},
          {"samples", err_mm.size()},
          {"ee_error_vs_chunk_mm", to_json(e)},
          {"ee_error_vs_command_mm", to_json(summarize(servo_err_mm))},
          {"servo_expiries", servo.core().counters().expiries},
          {"command_tool_speed_max_over_limit", worst_speed_ratio},
          {"sim_commands_missing", sim.counters().commands_missing}};
}

struct Options {
  int ticks = 100000;
  std::vector<std::string> tasks;  // empty: every task
  int64_t seed = 1;
  double max_s = 30.0;
  bool auth_only = false;
};

// The closed loop on each task; the worst task's p99 tool errors beside the rows.
void tracking_section(const gap::RobotModel& robot, const Options& o, nlohmann::json& out) {
  std::vector<std::string> tasks = o.tasks;
  if (tasks.empty())
    for (const auto& t : gap::sim_bridge::task_specs()) tasks.push_back(t.name);
  nlohmann::json tracking = nlohmann::json::array();
  double worst_cmd = 0.0, worst_chunk = 0.0;
  for (const auto& t : tasks) {
    tracking.push_back(bench_tracking(robot, t, o.seed, o.max_s));
    worst_cmd = std::max(worst_cmd, tracking.back()["ee_error_vs_command_mm"]["p99"].get<double>());
    worst_chunk = std::max(worst_chunk, tracking.back()["ee_error_vs_chunk_mm"]["p99"].get<double>());
  }
  out["tracking"] = tracking;
  out["tracking_ee_error_vs_command_p99_mm_worst_task"] = worst_cmd;
  out["tracking_ee_error_vs_chunk_p99_mm_worst_task"] = worst_chunk;
}

int run_bench(const Options& o) {
  gap::set_log_level(gap::LogLevel::kError);
  gap::rt_log_start();
  const gap::RobotModel robot = gap::RobotModel::load(gap::default_robot_path());
  nlohmann::json out;
  out["benchmark"] = "servo";
  if (o.auth_only) {
    out["auth"] = bench_auth(robot, o.ticks / 4);
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }
  out["core"] = bench_core(robot, o.ticks, false);
  out["core_ensemble"] = bench_core(robot, o.ticks / 4, true);
  out["core_hostile"] = bench_core(robot, o.ticks, false, true);
  out["hostile_over_tracking_tick_p99"] =
      out["core_hostile"]["tick_cpu_us"]["p99"].get<double>() / out["core"]["tick_cpu_us"]["p99"].get<double>();
  out["node_memq"] = bench_node(robot, o.ticks / 2);
  out["auth"] = bench_auth(robot, o.ticks / 4);
  tracking_section(robot, o, out);
  out["targets"] = {{"tick_us_p99_max", 20.0}, {"allocations_per_tick", 0}, {"ee_error_p99_mm_max", 5.0}};
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("gap-bench servo: servo tick compute time, allocations per tick, closed-loop tracking", "gap-bench servo");
  Options o;
  app.add_option("--ticks", o.ticks, "ticks for the compute-time measurements")->check(CLI::Range(1000, 10000000));
  app.add_option("--task", o.tasks, "tracking task(s) (default: every task)");
  app.add_option("--seed", o.seed, "placement seed of the tracking episodes");
  app.add_option("--max-s", o.max_s, "longest tracking episode [s of sim time]");
  app.add_flag("--auth-only", o.auth_only, "run only the authentication section");
  return gap::run_main(app, argc, argv, [&] { return run_bench(o); });
}
