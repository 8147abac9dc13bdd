// SimNode over memq://: lockstep protocol, determinism, hostile ARM_COMMANDs, SIM_CONTROL.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "gap/common/channels.hpp"
#include "sim_test_util.hpp"

using gap::arm_command_t;
using gap::arm_state_t;

namespace {

/// Answers each ARM_STATE with a position command that sweeps the joints (a stand-in for
/// gap-servo), and records the raw ARM_STATE payloads.
class Answerer {
 public:
  explicit Answerer(gap::LcmNode& node)
      : pub_(node, gap::channels::kArmCommand), sub_(node, gap::channels::kArmState) {
    node.lcm().subscribe(gap::channels::kArmState, &Answerer::on_raw, this);
    sub_.on_message([this](const arm_state_t& s) { answer(s); });
    cmd_ = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION);
  }
  std::vector<std::vector<uint8_t>> payloads;
  bool enabled = true;

 private:
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& /*channel*/) {
    const auto* p = static_cast<const uint8_t*>(rbuf->data);
    payloads.emplace_back(p, p + rbuf->data_size);
  }
  void answer(const arm_state_t& s) {
    if (!enabled) return;
    const double t = static_cast<double>(s.utime) * 1e-6;
    for (size_t i = 0; i < 6; ++i) {
      cmd_.q[i] = 0.4 * std::sin(1.3 * t + static_cast<double>(i));
      cmd_.dq[i] = 0.52 * std::cos(1.3 * t + static_cast<double>(i));
    }
    cmd_.gripper = 0.5 + 0.5 * std::sin(t);
    cmd_.utime = s.utime;
    cmd_.state_seq = s.seq;
    pub_.publish(&cmd_);
  }
  gap::Publisher<arm_command_t> pub_;
  gap::LatestSubscription<arm_state_t> sub_;
  arm_command_t cmd_;
};

std::vector<std::vector<uint8_t>> run_episode(const std::string& task, int ticks) {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.task = task;
  cfg.seed = 5;
  gap::sim_bridge::SimNode sim(node, robot, cfg);
  Answerer answerer(node);
  for (int k = 0; k < ticks; ++k) REQUIRE(sim.lockstep_tick());
  CHECK(sim.counters().commands_missing == 0);
  return answerer.payloads;
}

}  // namespace

TEST_CASE("lockstep: ARM_STATE k is answered by ARM_COMMAND state_seq = k before tick k+1") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(node, robot, gap::sim_bridge::testing::config());
  Answerer answerer(node);
  for (int k = 0; k < 200; ++k) {
    sim.publish();
    CHECK(sim.state_seq() == k);
    CHECK(sim.last_state().utime == 1000 * k);
    CHECK_FALSE(sim.command_ready());
    node.handle_pending();
    REQUIRE(sim.command_ready());
    sim.advance();
  }
  CHECK(sim.last_state().command_seq == 198);  // state k reports the command applied in k-1
  CHECK(sim.world().counters().accepted == 200);
}

TEST_CASE("lockstep is deterministic: two runs give bit-identical ARM_STATE payloads") {
  for (const char* task : {"stack", "threading"}) {
    const auto a = run_episode(task, 3000);
    const auto b = run_episode(task, 3000);
    REQUIRE(a.size() == 3000);
    REQUIRE(b.size() == a.size());
    size_t differing = 0;
    for (size_t i = 0; i < a.size(); ++i) differing += a[i] == b[i] ? 0 : 1;
    CHECK(differing == 0);
  }
}

TEST_CASE("lockstep without an answer: steps after max_pumps, counts it, holds") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(node, robot, gap::sim_bridge::testing::config());
  for (int k = 0; k < 50; ++k) CHECK_FALSE(sim.lockstep_tick(2));
  CHECK(sim.counters().commands_missing == 50);
  CHECK(sim.last_state().utime == 49000);
}

TEST_CASE("hostile ARM_COMMAND traffic never crashes the sim nor moves it past its limits") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(node, robot, gap::sim_bridge::testing::config());
  gap::Publisher<arm_command_t> pub(node, gap::channels::kArmCommand);
  std::vector<uint8_t> junk(333);
  uint32_t x = 12345;
  auto next = [&x] {
    x = x * 1664525u + 1013904223u;
    return x;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  uint64_t sent_bad = 0;
  for (int k = 0; k < 4000; ++k) {
    sim.publish();
    const auto& st = sim.last_state();
    for (int i = 0; i < 6; ++i) {
      const auto& l = robot.joint(i).limits;
      REQUIRE(st.q[static_cast<size_t>(i)] >= l.lower - 1e-3);
      REQUIRE(st.q[static_cast<size_t>(i)] <= l.upper + 1e-3);
    }
    auto c = gap::sim_bridge::testing::command(static_cast<int8_t>(next() % 5));
    c.state_seq = st.seq;
    for (size_t i = 0; i < 6; ++i) {
      c.q[i] = (static_cast<double>(next() % 2001) - 1000.0) * 0.01;
      c.dq[i] = (static_cast<double>(next() % 2001) - 1000.0) * 0.05;
      c.tau[i] = (static_cast<double>(next() % 2001) - 1000.0) * 0.5;
      c.kp[i] = static_cast<double>(next() % 5000);
      c.kd[i] = static_cast<double>(next() % 300);
    }
    switch (next() % 5) {
      case 0: {  // garbage bytes
        for (auto& b : junk) b = static_cast<uint8_t>(next());
        node.lcm().publish(gap::channels::kArmCommand, junk.data(), static_cast<unsigned>(next() % junk.size()));
        ++sent_bad;
        break;
      }
      case 1:  // NaN
        c.q[next() % 6] = nan;
        pub.publish(&c);
        ++sent_bad;
        break;
      case 2:  // wrong size
        c.num_joints = static_cast<int32_t>(next() % 12);
        c.q.resize(static_cast<size_t>(c.num_joints));
        c.dq.resize(static_cast<size_t>(c.num_joints));
        c.tau.resize(static_cast<size_t>(c.num_joints));
        c.kp.resize(static_cast<size_t>(c.num_joints));
        c.kd.resize(static_cast<size_t>(c.num_joints));
        if (c.num_joints == 6) c.mode = 7;  // still bad: unknown mode
        pub.publish(&c);
        ++sent_bad;
        break;
      default:  // out of limits (clamped)
        pub.publish(&c);
        break;
    }
    node.handle_pending();
    sim.advance();
  }
  sim.publish();  // picks up the last tick's decode failure, if any
  const auto& w = sim.world().counters();
  CHECK(w.rejected == sent_bad);
  CHECK(sim.counters().decode_failures > 0);
  CHECK(w.clamped > 0);
}

TEST_CASE("SIM_CONTROL: reset switches task and placement and pause freezes time and bad requests are counted") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(node, robot, gap::sim_bridge::testing::config());
  gap::Publisher<gap::sim_control_t> control(node, gap::channels::kSimControl);
  gap::LatestSubscription<gap::sim_task_t> tasks(node, gap::channels::kSimTask);
  for (int k = 0; k < 10; ++k) sim.lockstep_tick(1);

  gap::sim_control_t c{};
  c.command = gap::sim_control_t::COMMAND_RESET;
  c.task = "threading";
  c.seed = 17;
  c.placement = "ood";
  c.perturbation = "lighting";
  control.publish(&c);
  node.handle_pending();
  sim.lockstep_tick(1);  // the reset is applied after this tick's step
  sim.publish();
  node.handle_pending();
  REQUIRE(tasks.latest() != nullptr);
  CHECK(tasks.latest()->task == "threading");
  CHECK(tasks.latest()->seed == 17);
  CHECK(tasks.latest()->placement == "ood");
  CHECK(tasks.latest()->num_objects == 2);
  CHECK(tasks.latest()->elapsed_s == 0.0);
  CHECK(sim.world().perturbation() == gap::sim_bridge::Perturbation::kLighting);
  // Time stays monotonic across resets and jumps by reset_time_gap_ms (the servo re-syncs).
  CHECK(sim.last_state().utime == 11000 + 100000);
  sim.advance();

  c.task = "no_such_task";
  control.publish(&c);
  c.task = "";
  c.placement = "sideways";
  control.publish(&c);
  node.handle_pending();
  sim.lockstep_tick(1);
  CHECK(sim.counters().controls_rejected == 2);
  CHECK(sim.world().task().name == "threading");

  c = gap::sim_control_t{};
  c.command = gap::sim_control_t::COMMAND_PAUSE;
  control.publish(&c);
  node.handle_pending();
  sim.lockstep_tick(1);
  const int64_t t_paused = sim.world().time_us();
  for (int k = 0; k < 20; ++k) sim.lockstep_tick(1);
  CHECK(sim.world().time_us() == t_paused);
  c.command = gap::sim_control_t::COMMAND_RESUME;
  control.publish(&c);
  node.handle_pending();
  for (int k = 0; k < 20; ++k) sim.lockstep_tick(1);
  CHECK(sim.world().time_us() > t_paused);
}

TEST_CASE("ESTOP engage holds the arm and flags FAULT_ESTOP") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(node, robot, gap::sim_bridge::testing::config());
  gap::Publisher<gap::estop_t> estop(node, gap::channels::kEstop);
  gap::estop_t e{};
  e.engage = true;
  e.source = "test";
  estop.publish(&e);
  node.handle_pending();
  sim.lockstep_tick(1);
  sim.publish();
  CHECK((sim.last_state().fault_flags & arm_state_t::FAULT_ESTOP) != 0);
}

TEST_CASE("auto_reset starts the next seed after success") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.auto_reset = true;
  cfg.auto_reset_delay_s = 0.1;
  cfg.task = "pick_place";
  cfg.seed = 4;
  gap::sim_bridge::SimNode sim(node, robot, cfg);
  std::array<double, 3> t{};
  std::array<double, 4> q{};
  sim.world().body_pose("target", &t, &q);
  sim.world().set_body_pose("cylinder", {t[0], t[1], 0.03}, {1, 0, 0, 0});
  for (int k = 0; k < 99; ++k) sim.lockstep_tick(1);
  CHECK(sim.world().seed() == 4);
  for (int k = 0; k < 3; ++k) sim.lockstep_tick(1);
  CHECK(sim.world().seed() == 5);
  CHECK_FALSE(sim.world().success());
  CHECK(sim.counters().resets == 2);
}

namespace {
/// EPISODE events and ARM_STATE utimes in the order a subscriber receives them.
struct EpisodeTape {
  explicit EpisodeTape(gap::LcmNode& node) {
    node.lcm().subscribe(gap::channels::kEpisode, &EpisodeTape::on_episode, this);
    node.lcm().subscribe(gap::channels::kArmState, &EpisodeTape::on_state, this);
  }
  void on_episode(const lcm::ReceiveBuffer* b, const std::string& /*channel*/) {
    gap::episode_t e;
    REQUIRE(e.decode(b->data, 0, static_cast<int>(b->data_size)) > 0);
    events.push_back(e);
    next_state_utime.push_back(-1);
  }
  void on_state(const lcm::ReceiveBuffer* b, const std::string& /*channel*/) {
    gap::arm_state_t s;
    REQUIRE(s.decode(b->data, 0, static_cast<int>(b->data_size)) > 0);
    if (!next_state_utime.empty() && next_state_utime.back() < 0) next_state_utime.back() = s.utime;
  }
  std::vector<gap::episode_t> events;
  std::vector<int64_t> next_state_utime;  // per event: the first ARM_STATE after it
};
}  // namespace

TEST_CASE("auto_reset with episode_events marks each episode: start before its first state and stop with the label") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.auto_reset = true;
  cfg.auto_reset_delay_s = 0.1;
  cfg.seed = 4;
  EpisodeTape tape(node);
  gap::Publisher<gap::sim_control_t> control(node, gap::channels::kSimControl);
  gap::sim_bridge::SimNode sim(node, robot, cfg);
  std::array<double, 3> t{};
  std::array<double, 4> q{};
  sim.world().body_pose("target", &t, &q);
  sim.world().set_body_pose("cylinder", {t[0], t[1], 0.03}, {1, 0, 0, 0});  // success at once
  for (int k = 0; k < 103; ++k) sim.lockstep_tick(1);
  node.handle_pending();
  REQUIRE(tape.events.size() == 3);
  const auto& e = tape.events;
  CHECK(e[0].event == +gap::episode_t::EVENT_START);
  CHECK(e[0].episode == 0);
  CHECK(e[0].seed == 4);
  CHECK(e[0].task == "pick_place");
  CHECK(e[0].placement == "id");
  CHECK(tape.next_state_utime[0] == e[0].utime);  // the episode's first state
  CHECK(e[1].event == +gap::episode_t::EVENT_STOP);
  CHECK(e[1].episode == 0);
  CHECK(e[1].success);
  CHECK(e[1].steps >= 0);  // never the old discard encoding
  CHECK(e[1].utime > e[0].utime);
  CHECK(e[2].event == +gap::episode_t::EVENT_START);
  CHECK(e[2].episode == 1);
  CHECK(e[2].seed == 5);
  CHECK(tape.next_state_utime[2] == e[2].utime);
  CHECK(e[2].utime > e[1].utime);

  // A SIM_CONTROL reset before the episode ended: it is no data.
  gap::sim_control_t c{};
  c.command = gap::sim_control_t::COMMAND_RESET;
  c.seed = 9;
  control.publish(&c);
  for (int k = 0; k < 3; ++k) sim.lockstep_tick(1);
  node.handle_pending();
  REQUIRE(tape.events.size() == 5);
  CHECK(e[3].event == +gap::episode_t::EVENT_DISCARD);
  CHECK(e[3].episode == 1);
  CHECK(e[4].event == +gap::episode_t::EVENT_START);
  CHECK(e[4].seed == 9);
  CHECK(sim.counters().episodes_started == 3);
  CHECK(sim.counters().episodes_stopped == 1);
  CHECK(sim.counters().episodes_discarded == 1);
}

TEST_CASE("auto_reset without episode_events publishes no EPISODE and lockstep never does") {
  for (const bool auto_reset : {true, false}) {
    gap::LcmNode node("memq://");
    const auto robot = gap::sim_bridge::testing::robot();
    auto cfg = gap::sim_bridge::testing::config();
    cfg.auto_reset = auto_reset;
    cfg.episode_events = !auto_reset;  // on without auto_reset: still nothing to mark
    cfg.auto_reset_delay_s = 0.1;
    EpisodeTape tape(node);
    gap::sim_bridge::SimNode sim(node, robot, cfg);
    std::array<double, 3> t{};
    std::array<double, 4> q{};
    sim.world().body_pose("target", &t, &q);
    sim.world().set_body_pose("cylinder", {t[0], t[1], 0.03}, {1, 0, 0, 0});
    for (int k = 0; k < 103; ++k) sim.lockstep_tick(1);
    node.handle_pending();
    CHECK(tape.events.empty());
    CHECK(sim.counters().resets == (auto_reset ? 2u : 1u));
  }
}

TEST_CASE("realtime: a replayed or future-stamped ARM_COMMAND is dropped and a fresh one moves the arm") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.clock = "realtime";  // driven tick by tick here; only the command rule differs from lockstep
  gap::sim_bridge::SimNode sim(node, robot, cfg);
  gap::Publisher<arm_command_t> pub(node, gap::channels::kArmCommand);
  const std::array<double, 6> target{0.3, -0.2, 0.2, 0.0, 0.3, 0.0};
  auto send = [&](int64_t utime) {
    arm_command_t c = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, target);
    c.utime = utime;
    c.state_seq = sim.state_seq();
    pub.publish(&c);
    node.handle_pending();
  };
  // 300 ticks: the arm holds where it started.
  for (int k = 0; k < 300; ++k) {
    sim.publish();
    sim.advance();
  }
  const std::vector<double> start = sim.last_state().q;
  const int64_t now = sim.last_state().utime;
  const uint64_t stale0 = sim.counters().commands_stale;
  SECTION("older than drive.command_timeout_ms (a replay) or ahead of the sim clock: ignored") {
    for (int k = 0; k < 200; ++k) {
      sim.publish();
      send(k % 2 == 0 ? now - 250000 : sim.last_state().utime + 500000);
      sim.advance();
    }
    sim.publish();
    CHECK(sim.counters().commands_stale - stale0 == 200);
    for (size_t i = 0; i < 6; ++i) CHECK(sim.last_state().q[i] == Approx(start[i]).margin(2e-3));
  }
  SECTION("answering the state just published: followed") {
    for (int k = 0; k < 200; ++k) {
      sim.publish();
      send(sim.last_state().utime);
      sim.advance();
    }
    sim.publish();
    CHECK(sim.counters().commands_stale == stale0);
    CHECK(std::fabs(sim.last_state().q[0] - start[0]) > 0.05);
  }
}
