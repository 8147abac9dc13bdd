#include "gap/soak/garbage.hpp"

#include <gap/estop_t.hpp>
#include <gap/sim_control_t.hpp>

#include <cmath>
#include <limits>

#include "gap/common/channels.hpp"

namespace gap::soak {

namespace {

constexpr int kJoints = 6;

template <typename T>
std::vector<uint8_t> encode(const T& msg) {
  std::vector<uint8_t> b(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(b.data(), 0, static_cast<int>(b.size()));
  return b;
}

// A prefix strictly shorter than the encoding (at least the 8-byte fingerprint survives when
// possible, so that the receiver gets past the type check and fails on the body).
std::vector<uint8_t> truncated(std::vector<uint8_t> b, Rng& rng) {
  if (b.size() <= 1) return {};
  const size_t lo = b.size() > 9 ? 8 : 0;
  b.resize(lo + rng.below(b.size() - lo));
  return b;
}

std::vector<uint8_t> random_bytes(Rng& rng) {
  std::vector<uint8_t> b(rng.below(1500));
  for (auto& x : b) x = static_cast<uint8_t>(rng.next());
  return b;
}

double bad_value(const std::string& kind) {
  if (kind == "nan") return std::numeric_limits<double>::quiet_NaN();
  if (kind == "inf") return std::numeric_limits<double>::infinity();
  return 1e300;
}

gap::arm_state_t default_state() {
  gap::arm_state_t s{};
  s.num_joints = kJoints;
  s.q.assign(kJoints, 0.0);
  s.dq.assign(kJoints, 0.0);
  s.tau.assign(kJoints, 0.0);
  s.ee_orientation[0] = 1.0;
  return s;
}

gap::arm_command_t default_command() {
  gap::arm_command_t c{};
  c.num_joints = kJoints;
  for (auto* v : {&c.q, &c.dq, &c.tau, &c.kp, &c.kd}) v->assign(kJoints, 0.0);
  return c;
}

gap::action_chunk_t default_chunk() {
  gap::action_chunk_t c{};
  c.source = "soak";
  c.dt = 0.1;
  c.horizon = 9;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  c.position.assign(9, std::vector<double>(3, 0.3));
  c.orientation.assign(9, std::vector<double>{1.0, 0.0, 0.0, 0.0});
  c.gripper.assign(9, 1.0);
  c.num_joints = 0;
  c.joint_q.assign(9, std::vector<double>{});
  return c;
}

std::vector<uint8_t> state_garbage(const std::string& kind, Rng& rng, const Templates& t) {
  gap::arm_state_t s = t.have_state ? t.state : default_state();
  const size_t j = rng.below(static_cast<uint64_t>(std::max(1, s.num_joints)));
  if (kind == "wrong_size") {
    const int n = rng.below(2) == 0 ? kJoints - 1 - static_cast<int>(rng.below(3)) : kJoints + 1 + static_cast<int>(rng.below(3));
    s.num_joints = n;
    s.q.resize(static_cast<size_t>(n), 0.0);
    s.dq.resize(static_cast<size_t>(n), 0.0);
    s.tau.resize(static_cast<size_t>(n), 0.0);
  } else if (kind == "stale") {
    s.utime -= 10'000'000 + static_cast<int64_t>(rng.below(10'000'000));
    s.seq -= 10000;
  } else if (kind == "nan" || kind == "inf" || kind == "huge") {
    // 1e300 only in the velocity: no arm moves at 1e300 rad/s, and a finite huge position
    // is what a broken encoder reports (the servo must not take it as a command target).
    auto& v = (kind == "huge" || rng.below(2) == 0) ? s.dq : s.q;
    if (j < v.size()) v[j] = bad_value(kind);
  }
  return encode(s);
}

std::vector<uint8_t> command_garbage(const std::string& kind, Rng& rng, const Templates& t) {
  gap::arm_command_t c = t.have_command ? t.command : default_command();
  const size_t j = rng.below(kJoints);
  if (kind == "wrong_size") {
    const int n = rng.below(2) == 0 ? 3 : 7;
    c.num_joints = n;
    for (auto* v : {&c.q, &c.dq, &c.tau, &c.kp, &c.kd}) v->resize(static_cast<size_t>(n), 0.0);
  } else {
    // nan / inf only: a finite command is clamped and obeyed by design (see garbage.hpp).
    const double x = bad_value(kind);
    switch (rng.below(4)) {
      case 0: if (j < c.q.size()) c.q[j] = x; break;
      case 1: if (j < c.dq.size()) c.dq[j] = x; break;
      case 2: if (j < c.tau.size()) c.tau[j] = x; break;
      default: c.gripper = x; break;
    }
  }
  return encode(c);
}

std::vector<uint8_t> chunk_garbage(const std::string& kind, Rng& rng, const Templates& t) {
  gap::action_chunk_t c = t.have_chunk ? t.chunk : default_chunk();
  c.session = static_cast<int64_t>(rng.next() >> 1);
  c.source = "soak";
  const size_t h = static_cast<size_t>(std::max(1, c.horizon));
  const size_t i = rng.below(h);
  if (kind == "wrong_size") {
    // The declared sizes disagree with the contract (horizon 0 or > 64, a joint chunk for 3 joints).
    switch (rng.below(3)) {
      case 0:
        c.horizon = 0;
        c.position.clear(); c.orientation.clear(); c.gripper.clear(); c.joint_q.clear();
        break;
      case 1:
        c.horizon = 65;
        c.position.assign(65, std::vector<double>(3, 0.3));
        c.orientation.assign(65, std::vector<double>{1.0, 0.0, 0.0, 0.0});
        c.gripper.assign(65, 1.0);
        c.joint_q.assign(65, std::vector<double>(static_cast<size_t>(c.num_joints), 0.0));
        break;
      default:
        c.kind = gap::action_chunk_t::KIND_JOINT;
        c.num_joints = 3;
        c.joint_q.assign(h, std::vector<double>(3, 0.0));
        break;
    }
  } else if (kind == "stale") {
    c.obs_utime -= 10'000'000 + static_cast<int64_t>(rng.below(10'000'000));
    c.utime = c.obs_utime;
  } else if (kind == "huge") {
    // 1e300 where the contract rejects it: dt (1 ms .. 2 s) or a quaternion (unit length).
    if (rng.below(2) == 0) c.dt = 1e300;
    else if (i < c.orientation.size()) c.orientation[i][rng.below(4)] = 1e300;
  } else {
    const double x = bad_value(kind);
    switch (rng.below(3)) {
      case 0: if (i < c.position.size()) c.position[i][rng.below(3)] = x; break;
      case 1: if (i < c.orientation.size()) c.orientation[i][rng.below(4)] = x; break;
      default: c.dt = x; break;
    }
  }
  return encode(c);
}

std::vector<uint8_t> task_garbage(const std::string& kind, Rng& rng, const Templates& t) {
  gap::sim_task_t s = t.have_task ? t.task : gap::sim_task_t{};
  if (kind == "stale") {
    s.utime -= 10'000'000;
    s.seq -= 100;
  } else if (s.num_objects > 0) {
    const size_t o = rng.below(static_cast<uint64_t>(s.num_objects));
    s.object_position[o][rng.below(3)] = bad_value(kind);
  } else {
    s.elapsed_s = bad_value(kind);
  }
  return encode(s);
}

}  // namespace

std::vector<std::string> flood_channels() {
  return {channels::kArmState, channels::kArmCommand, channels::kPolicyAction, channels::kSimTask,
          channels::kEstop, channels::kSimControl};
}

Garbage make_garbage(Rng& rng, const Templates& t) {
  static const std::vector<std::string> channel_list = flood_channels();
  Garbage g;
  g.channel = channel_list[rng.below(channel_list.size())];
  static const char* const kinds[] = {"random_bytes", "truncated", "wrong_size", "nan", "inf", "huge", "stale"};
  g.kind = kinds[rng.below(7)];
  const std::string& ch = g.channel;
  const bool decodable_kind = g.kind != "random_bytes" && g.kind != "truncated";
  // ESTOP and SIM_CONTROL carry no numbers to poison: only undecodable garbage there (a
  // decodable engage or reset is a legitimate command).
  if ((ch == channels::kEstop || ch == channels::kSimControl) && decodable_kind) g.kind = "truncated";
  // ARM_COMMAND: finite values and old stamps are in-contract (clamped / obeyed): NaN or Inf.
  if (ch == channels::kArmCommand && (g.kind == "huge" || g.kind == "stale")) g.kind = rng.below(2) == 0 ? "nan" : "inf";
  if (ch == channels::kSimTask && g.kind == "wrong_size") g.kind = "truncated";
  if (g.kind == "random_bytes") {
    g.bytes = random_bytes(rng);
    return g;
  }
  std::vector<uint8_t> b;
  const std::string kind = g.kind == "truncated" ? "valid" : g.kind;
  if (ch == channels::kArmState) b = state_garbage(kind, rng, t);
  else if (ch == channels::kArmCommand) b = command_garbage(kind, rng, t);
  else if (ch == channels::kPolicyAction) b = chunk_garbage(kind, rng, t);
  else if (ch == channels::kSimTask) b = task_garbage(kind, rng, t);
  else if (ch == channels::kEstop) {
    gap::estop_t e{};
    e.engage = true;
    e.source = "soak";
    b = encode(e);
  } else {
    gap::sim_control_t c{};
    c.command = gap::sim_control_t::COMMAND_PAUSE;
    b = encode(c);
  }
  g.bytes = g.kind == "truncated" ? truncated(std::move(b), rng) : std::move(b);
  return g;
}

}  // namespace gap::soak
