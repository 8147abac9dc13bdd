// Authenticated channels end to end: gap-sim + gap-servo in lockstep over memq:// with
// authentication on, a keyed chunk source, and an attacker on the same bus (unsigned,
// replayed, wrongly-keyed and garbage POLICY_ACTION / ARM_COMMAND / ESTOP release). The arm's
// commands must be identical, tick by tick, to a run without the attacker; an ESTOP engage
// from an unkeyed sender must still stop the arm. Deterministic: sim time only.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/estop_t.hpp>

#include <algorithm>
#include <cstring>
#include <random>
#include <vector>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/sim_node.hpp"
#include "servo_sim_rig.hpp"

namespace {

const gap::RobotModel& robot() {
  static const gap::RobotModel r = gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml");
  return r;
}

gap::sim_bridge::SimConfig sim_config() {
  gap::sim_bridge::SimConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  c.models_dir = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models";
  c.camera.enabled = false;
  return c;
}

gap::controller::ServoConfig servo_config() {
  gap::controller::ServoConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  return c;
}

template <class M>
std::vector<uint8_t> encode(const M& msg) {
  std::vector<uint8_t> b(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(b.data(), 0, static_cast<int>(b.size()));
  return b;
}

// Raw bytes of every message on a channel, as an eavesdropper records them.
struct Tap {
  std::vector<std::vector<uint8_t>> messages;
  void on(const lcm::ReceiveBuffer* rb, const std::string&) {
    const auto* d = static_cast<const uint8_t*>(rb->data);
    messages.emplace_back(d, d + rb->data_size);
  }
};

struct Tick {
  int64_t state_seq;
  std::vector<double> q, dq;
  double gripper;
  bool operator==(const Tick& o) const {
    return state_seq == o.state_seq && q == o.q && dq == o.dq && gripper == o.gripper;
  }
};

struct RunResult {
  std::vector<Tick> commands;
  int state_during_estop = -1;
  int state_at_end = -1;
  double tool_moved_during_estop_mm = 0.0;
  uint64_t rejected = 0, fail_safe = 0, sim_commands_rejected = 0, servo_chunks_rejected = 0;
  uint64_t attacks = 0;
};

constexpr int kTicks = 4500;
constexpr int kKeyedEngage = 1000, kKeyedRelease = 1200, kUnkeyedEngage = 1500, kFinalRelease = 3200;

RunResult run(bool attacker, bool auth_on = true) {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::Key{1, {7, 7, 7}});
  auto policy = gap::auth::Policy::parse(
      "key_file=/unused;status_ms=0;channel.POLICY_ACTION=expert;channel.ARM_COMMAND=servo;channel.ESTOP=*");
  auto ctx = std::make_shared<gap::auth::Context>(policy, keys, "servo");
  gap::LcmNode node("memq://", auth_on ? ctx : nullptr);
  gap::sim_bridge::SimNode sim(node, robot(), sim_config());
  gap::controller::ServoNode servo(node, robot(), servo_config());
  gap::Publisher<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 16384);
  if (auth_on) chunks.sign_as("expert");
  gap::Publisher<gap::estop_t> operator_estop(node, gap::channels::kEstop);
  if (auth_on) operator_estop.sign_as("operator");
  // A process that has the key but may not send chunks.
  gap::Publisher<gap::action_chunk_t> keyed_intruder(node, gap::channels::kPolicyAction, 16384);
  if (auth_on) keyed_intruder.sign_as("teleop");

  Tap chunk_tap, command_tap, estop_tap;
  node.lcm().subscribe(gap::channels::kPolicyAction, &Tap::on, &chunk_tap);
  node.lcm().subscribe(gap::channels::kArmCommand, &Tap::on, &command_tap);
  node.lcm().subscribe(gap::channels::kEstop, &Tap::on, &estop_tap);
  RunResult r;
  gap::LatestSubscription<gap::arm_command_t> commands(node, gap::channels::kArmCommand);
  commands.on_message([&](const gap::arm_command_t& c) { r.commands.push_back({c.state_seq, c.q, c.dq, c.gripper}); });

  const auto path = gap::testing::pick_and_place_path(0.3);
  gap::action_chunk_t c{};
  c.num_joints = 0;
  c.horizon = 9;
  c.dt = 0.1;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  c.session = 42;
  c.source = "scripted";
  c.position.assign(9, std::vector<double>(3, 0.0));
  c.orientation.assign(9, std::vector<double>(4, 0.0));
  c.gripper.assign(9, 1.0);
  std::mt19937 rng(3);
  Eigen::Vector3d tool_at_engage = Eigen::Vector3d::Zero();
  std::vector<std::vector<uint8_t>> operator_estops;  // the keyed release, to replay
  for (int k = 0; k < kTicks; ++k) {
    sim.publish();
    const gap::arm_state_t& s = sim.last_state();
    const double t = static_cast<double>(s.utime) * 1e-6;
    if (k % 100 == 0) {
      c.obs_utime = c.utime = s.utime;
      for (int i = 0; i < 9; ++i) {
        Eigen::Vector3d p;
        double yw = 0, g = 1;
        path.at(t + 0.1 * (i + 1), &p, &yw, &g);
        const auto ii = static_cast<size_t>(i);
        c.position[ii] = {p.x(), p.y(), p.z()};
        const Eigen::Quaterniond q = gap::testing::tool_down(yw);
        c.orientation[ii] = {q.w(), q.x(), q.y(), q.z()};
        c.gripper[ii] = g;
      }
      chunks.publish(&c);
    }
    gap::estop_t e{};
    e.utime = s.utime;
    e.source = "operator";
    e.reason = "test";
    if (k == kKeyedEngage || k == kKeyedRelease || k == kFinalRelease) {
      e.engage = k == kKeyedEngage;
      operator_estop.publish(&e);
    }
    if (k == kKeyedRelease + 1) operator_estops = {estop_tap.messages.back()};  // the release (an engage
                                                                                // is accepted from anyone)
    if (k == kUnkeyedEngage) {
      // The red button on a panel without the key: accepted (fail-safe).
      e.engage = true;
      const auto b = encode(e);
      node.lcm().publish(gap::channels::kEstop, b.data(), static_cast<unsigned>(b.size()));
      tool_at_engage = Eigen::Vector3d(s.ee_position[0], s.ee_position[1], s.ee_position[2]);
    }
    if (attacker && k > kKeyedRelease && k % 37 == 0) {
      auto send = [&](const char* ch, const std::vector<uint8_t>& b) {
        node.lcm().publish(ch, b.data(), static_cast<unsigned>(b.size()));
        ++r.attacks;
      };
      // Unsigned: a chunk to a far corner, a release, a command straight to the arm.
      gap::action_chunk_t evil = c;
      for (auto& p : evil.position) p = {0.6, -0.4, 0.05};
      send(gap::channels::kPolicyAction, encode(evil));
      gap::estop_t release = e;
      release.engage = false;
      send(gap::channels::kEstop, encode(release));
      gap::arm_command_t cmd = servo.last_command();
      cmd.state_seq = s.seq;
      for (auto& q : cmd.q) q += 0.3;
      send(gap::channels::kArmCommand, encode(cmd));
      // Replays of signed traffic: an old chunk, the operator's release, an earlier command.
      send(gap::channels::kPolicyAction, chunk_tap.messages[rng() % chunk_tap.messages.size()]);
      for (const auto& m : operator_estops) send(gap::channels::kEstop, m);
      send(gap::channels::kArmCommand, command_tap.messages[rng() % command_tap.messages.size()]);
      // Signed with the key, but by a sender the policy does not allow on POLICY_ACTION.
      keyed_intruder.publish(&evil);
      ++r.attacks;
      // Garbage trailers: a signed chunk with its MAC or counter bytes flipped.
      auto g = chunk_tap.messages.back();
      g[g.size() - 1 - rng() % 40] ^= static_cast<uint8_t>(1 + rng() % 255);
      send(gap::channels::kPolicyAction, g);
    }
    for (int pump = 0; pump < 8 && !sim.command_ready(); ++pump) node.handle_pending();
    node.handle_pending();  // everything the attacker sent arrives before the next tick
    sim.advance();
    if (k == kFinalRelease - 1) {
      r.state_during_estop = static_cast<int>(servo.core().state());
      const Eigen::Vector3d now(s.ee_position[0], s.ee_position[1], s.ee_position[2]);
      r.tool_moved_during_estop_mm = (now - tool_at_engage).norm() * 1e3;
    }
  }
  r.state_at_end = static_cast<int>(servo.core().state());
  r.rejected = ctx->stats().rejected();
  r.fail_safe = ctx->stats().fail_safe_accepted.load();
  return r;
}

}  // namespace

TEST_CASE("auth on: an attacker's unsigned or replayed chunks and commands and ESTOP releases change nothing", "[integration][auth]") {
  const RunResult clean = run(false);
  const RunResult attacked = run(true);
  INFO("attacks " << attacked.attacks << ", rejections " << attacked.rejected);
  REQUIRE(attacked.attacks > 500);
  // Without the attacker the only message without a MAC is the unkeyed engage (heard by the
  // servo and the sim), let through as fail-safe and not counted as a rejection.
  CHECK(clean.fail_safe == 2);
  CHECK(clean.rejected == 0);
  CHECK(attacked.fail_safe == 2);
  CHECK(attacked.rejected >= attacked.attacks);
  // The arm received exactly the same commands, tick by tick.
  REQUIRE(clean.commands.size() == attacked.commands.size());
  REQUIRE(clean.commands.size() >= static_cast<size_t>(kTicks - 1));
    auto first_difference = [](const RunResult& a, const RunResult& b) {
    for (size_t i = 0; i < std::min(a.commands.size(), b.commands.size()); ++i)
      if (!(a.commands[i] == b.commands[i])) return i;
    return a.commands.size() == b.commands.size() ? a.commands.size() : std::min(a.commands.size(), b.commands.size());
  };
  CHECK(first_difference(clean, attacked) == clean.commands.size());
  // The unkeyed engage stopped the arm; unsigned and replayed releases did not release it.
  for (const RunResult* r : {&clean, &attacked}) {
    CHECK(r->state_during_estop == +gap::servo_status_t::STATE_ESTOP);
    CHECK(r->tool_moved_during_estop_mm < 20.0);  // braking from the path's speed, then still
    // After the operator's keyed release the keyed chunks drive it again.
    CHECK(r->state_at_end != +gap::servo_status_t::STATE_ESTOP);
  }
  // The same attacker without authentication does move the arm: the rig can tell.
  const RunResult unprotected = run(true, false);
  CHECK(first_difference(clean, unprotected) < clean.commands.size());
  CHECK(unprotected.state_during_estop != +gap::servo_status_t::STATE_ESTOP);  // released by the attacker
}
