// TeleopNode over memq:// with a fake arm: chunks follow a scripted input stream, the
// deadman (button and timeout) stops them, episodes come out as documented, a stale arm
// stops them too. Time is a ManualClock advanced in 1 ms steps: no wall-clock dependence.
#include <catch2/catch.hpp>

#include <gap/estop_t.hpp>
#include <gap/sim_task_t.hpp>

#include <memory>

#include "gap/teleop/teleop_node.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop;
using namespace gap::teleop::testing;

namespace {

EvdevConfig gamepad(const std::string& file) {
  EvdevConfig c;  // the defaults are the gamepad mapping of config/teleop.toml
  c.device = file;
  return c;
}

EvdevConfig spacemouse(const std::string& file) {
  EvdevConfig c;
  c.device = file;
  c.vx = "REL_X";
  c.vy = "-REL_Y";
  c.vz = "-REL_Z";
  c.wx = "REL_RX";
  c.wy = "-REL_RY";
  c.wz = "-REL_RZ";
  c.deadman = "";
  c.gripper_toggle = "BTN_0";
  c.episode_start = c.episode_success = c.episode_failure = c.episode_discard = "";
  c.episode_toggle = "BTN_1";
  return c;
}

struct Rig {
  gap::LcmNode node{"memq://"};
  gap::ManualClock clock{5'000'000};
  FakeArm arm{node};
  Recorder rec{node};
  std::unique_ptr<EvdevDevice> device;
  std::unique_ptr<TeleopNode> teleop;
  int64_t start_us = 0;
  bool arm_on = true;

  Rig(const TeleopConfig& config, const EvdevConfig& evdev) {
    device = std::make_unique<EvdevDevice>(evdev);
    teleop = std::make_unique<TeleopNode>(node, config, *device, &clock);
    start_us = clock.now_us();
  }
  double t() const { return static_cast<double>(clock.now_us() - start_us) * 1e-6; }
  /// Runs 1 ms ticks (arm state, teleop step, delivery) until script time `t_end` [s].
  void run_until(double t_end) {
    while (t() < t_end) {
      if (arm_on) arm.publish(clock.now_us());
      node.handle_pending();
      teleop->step();
      node.handle_pending();
      rec.drain(clock.now_us() - start_us);
      clock.advance_us(1000);
    }
  }
  /// Script time [s] at which chunk k was seen.
  double seen(size_t k) const { return static_cast<double>(rec.chunk_seen_us[k]) * 1e-6; }
};

TeleopConfig base_config() {
  TeleopConfig c;
  c.input = "evdev";
  c.task = "pick_place";
  return c;
}

}  // namespace

TEST_CASE("chunks follow a scripted gamepad stream and stop when the deadman is released") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.2, ABS_Y, -32767).abs(1.2, ABS_Y, 0).key(1.6, BTN_TL, 0);
  Rig rig(base_config(), gamepad(s.write("gamepad")));
  rig.run_until(2.5);
  const auto& chunks = rig.rec.chunk_list;
  REQUIRE(chunks.size() >= 14);
  CHECK(rig.seen(0) >= 0.0995);
  CHECK(rig.seen(0) <= 0.21);
  int64_t last_seq = -1;
  for (const auto& c : chunks) {
    CHECK(c.source == "teleop");
    CHECK(c.session == rig.teleop->session());
    CHECK(c.kind == +gap::action_chunk_t::KIND_EE_ABSOLUTE);
    CHECK(c.horizon == 9);
    CHECK(c.dt == Approx(0.1));
    CHECK(c.num_joints == 0);
    CHECK(c.seq > last_seq);
    last_seq = c.seq;
  }
  // Moving at 0.1 m/s along +x: steps 1 cm apart, and each chunk continues the previous one.
  int moving = 0;
  for (size_t k = 0; k + 1 < chunks.size(); ++k) {
    if (rig.seen(k) < 0.35 || rig.seen(k + 1) > 1.15) continue;
    ++moving;
    const auto& c = chunks[k];
    CHECK(c.position[1][0] - c.position[0][0] == Approx(0.01).margin(2e-4));
    CHECK(c.position[8][1] - c.position[0][1] == Approx(0.0).margin(1e-9));
    CHECK(c.position[8][2] - c.position[0][2] == Approx(0.0).margin(1e-9));
    CHECK(chunks[k + 1].position[0][0] == Approx(c.position[1][0]).margin(1e-6));
  }
  CHECK(moving >= 6);
  // Stick at rest from 1.2 s: holding chunks until the release at 1.6 s, then one stop chunk.
  size_t last = chunks.size() - 1;
  CHECK(rig.seen(last) >= 1.5995);
  CHECK(rig.seen(last) <= 1.701);
  CHECK(is_hold(chunks[last]));
  CHECK(rig.teleop->counters().stop_chunks == 1);
  CHECK(rig.teleop->counters().deadman_releases == 1);
  CHECK(rig.teleop->counters().engagements == 1);
  CHECK(!rig.teleop->engaged());
  // The arm went about 1 s x 0.1 m/s along x.
  CHECK(rig.arm.position().x() == Approx(0.30 + 0.10).margin(0.015));
  CHECK(rig.arm.position().y() == Approx(0.0).margin(1e-9));
}

TEST_CASE("the deadman timeout stops a SpaceMouse that goes silent, and garbage does not keep it alive") {
  Script s;
  for (double t = 0.1; t <= 1.0 + 1e-9; t += 0.02) s.rel(t, REL_X, 350);
  for (double t = 1.05; t < 2.5; t += 0.05) s.add(t, EV_REL, REL_MISC, 3);  // unmapped: ignored
  TeleopConfig config = base_config();
  Rig rig(config, spacemouse(s.write("spacemouse")));
  rig.run_until(3.0);
  const auto& chunks = rig.rec.chunk_list;
  REQUIRE(!chunks.empty());
  const size_t last = chunks.size() - 1;
  // Engaged until the last REL event + deadman_timeout_s, stopped within one tick after.
  CHECK(rig.seen(last) >= 1.0 + config.deadman_timeout_s - 0.1);
  CHECK(rig.seen(last) <= 1.0 + config.deadman_timeout_s + 0.1 + 0.001);
  CHECK(is_hold(chunks[last]));
  CHECK(rig.teleop->counters().deadman_timeouts == 1);
  CHECK(rig.teleop->counters().stop_chunks == 1);
  CHECK(rig.device->counters().ignored >= 28);
  // REL axes are at rest 0.1 s after their last event: chunks after 1.15 s hold still.
  for (size_t k = 0; k < chunks.size(); ++k)
    if (rig.seen(k) > 1.15) CHECK(is_hold(chunks[k]));
  CHECK(rig.arm.position().x() > 0.30 + 0.07);
}

TEST_CASE("episode marks: start and stop with a label and discard and ignored requests") {
  Script s;
  s.tap(0.1, BTN_NORTH);   // stop without an episode: ignored
  s.tap(0.2, BTN_START);   // episode 0
  s.tap(0.4, BTN_START);   // already open: ignored
  s.key(0.5, BTN_TL, 1).key(1.0, BTN_TL, 0);
  s.tap(1.2, BTN_NORTH);   // success
  s.tap(1.3, BTN_NORTH);   // after the stop, the label it has: ignored
  s.tap(1.4, BTN_START);   // episode 1
  s.tap(1.6, BTN_SELECT);  // discard
  s.tap(1.7, BTN_WEST);    // after a discard nothing to relabel: ignored
  s.tap(1.8, BTN_START);   // episode 2
  s.tap(2.0, BTN_WEST);    // failure
  s.tap(2.1, BTN_NORTH);   // after the stop: relabelled a success
  s.tap(2.2, BTN_SELECT);  // after the stop: discarded after all
  s.tap(2.3, BTN_NORTH);   // nothing left to relabel: ignored
  s.tap(2.4, BTN_START);   // episode 3, still open at shutdown: discarded
  Rig rig(base_config(), gamepad(s.write("episodes")));
  rig.run_until(2.7);
  rig.teleop->shutdown();
  rig.node.handle_pending();
  rig.rec.drain(0);
  const auto& ev = rig.rec.episode_list;
  using E = gap::episode_t;
  const std::vector<std::pair<int, int64_t>> expected = {
      {E::EVENT_START, 0}, {E::EVENT_STOP, 0},   {E::EVENT_START, 1},   {E::EVENT_DISCARD, 1}, {E::EVENT_START, 2},
      {E::EVENT_STOP, 2},  {E::EVENT_RELABEL, 2}, {E::EVENT_DISCARD, 2}, {E::EVENT_START, 3},   {E::EVENT_DISCARD, 3}};
  REQUIRE(ev.size() == expected.size());
  for (size_t i = 0; i < ev.size(); ++i) {
    CHECK(ev[i].event == expected[i].first);
    CHECK(ev[i].episode == expected[i].second);
    CHECK(ev[i].task == "pick_place");
    CHECK(ev[i].placement == "id");
    CHECK(ev[i].utime >= rig.start_us);
    if (i > 0) CHECK(ev[i].utime > ev[i - 1].utime);
  }
  CHECK(ev[1].success);
  CHECK(!is_discard(ev[1]));
  CHECK(ev[1].duration_s == Approx(1.0).margin(0.002));
  CHECK(ev[1].steps >= 5);  // chunks while the episode was open (deadman 0.5 - 1.0 s, + the stop chunk)
  CHECK(ev[1].steps <= 7);
  CHECK(is_discard(ev[3]));
  CHECK(ev[3].steps >= 0);  // EVENT_DISCARD: the old steps = -1 encoding is gone
  CHECK(!ev[5].success);
  CHECK(!is_discard(ev[5]));
  CHECK(ev[5].steps == 0);
  CHECK(ev[6].success);  // the relabel carries the new label
  CHECK(is_discard(ev[7]));
  CHECK(is_discard(ev[9]));
  const auto& c = rig.teleop->counters();
  CHECK(c.episodes_started == 4);
  CHECK(c.episodes_succeeded == 1);
  CHECK(c.episodes_failed == 1);
  CHECK(c.episodes_relabelled == 1);
  CHECK(c.episodes_discarded == 3);
  CHECK(c.episode_requests_ignored == 5);
}

TEST_CASE("is_discard: EVENT_DISCARD and the encoding of logs from before it") {
  gap::episode_t e{};
  e.event = gap::episode_t::EVENT_DISCARD;
  CHECK(is_discard(e));
  e.event = gap::episode_t::EVENT_STOP;
  e.steps = kDiscardedSteps;
  CHECK(is_discard(e));
  e.success = true;
  CHECK_FALSE(is_discard(e));
  e.success = false;
  e.steps = 0;
  CHECK_FALSE(is_discard(e));
  e.event = gap::episode_t::EVENT_RELABEL;
  CHECK_FALSE(is_discard(e));
}

TEST_CASE("episodes take task, seed and placement from SIM_TASK in simulation") {
  Script s;
  s.tap(0.2, BTN_START).tap(0.4, BTN_NORTH);
  TeleopConfig config = base_config();
  config.task = "";
  Rig rig(config, gamepad(s.write("simtask")));
  gap::Publisher<gap::sim_task_t> task_pub(rig.node, gap::channels::kSimTask);
  gap::sim_task_t task{};
  task.task = "stack";
  task.seed = 7;
  task.placement = "ood";
  task_pub.publish(&task);
  rig.run_until(0.6);
  const auto& ev = rig.rec.episode_list;
  REQUIRE(ev.size() == 2);
  CHECK(ev[0].task == "stack");
  CHECK(ev[0].seed == 7);
  CHECK(ev[0].placement == "ood");
  CHECK(ev[1].success);
}

TEST_CASE("a SpaceMouse toggle button starts and stops an episode, a long press discards") {
  Script s;
  s.key(0.1, BTN_1, 1).key(0.2, BTN_1, 0);  // start
  s.key(0.5, BTN_1, 1).key(0.6, BTN_1, 0);  // stop, success
  s.key(0.8, BTN_1, 1).key(0.9, BTN_1, 0);  // start
  s.key(1.0, BTN_1, 1).key(2.2, BTN_1, 0);  // long: discard
  Rig rig(base_config(), spacemouse(s.write("toggle")));
  rig.run_until(2.5);
  const auto& ev = rig.rec.episode_list;
  REQUIRE(ev.size() == 4);
  CHECK(ev[1].success);
  CHECK(is_discard(ev[3]));
}

TEST_CASE("the gripper follows requests only while engaged") {
  Script s;
  s.key(0.1, BTN_TL, 1).tap(0.3, BTN_SOUTH).key(0.6, BTN_TL, 0);  // close while engaged
  s.tap(0.8, BTN_SOUTH);                                         // not engaged: no effect
  s.key(1.0, BTN_TL, 1).key(1.3, BTN_TL, 0);
  Rig rig(base_config(), gamepad(s.write("gripper")));
  rig.run_until(1.5);
  const auto& chunks = rig.rec.chunk_list;
  REQUIRE(chunks.size() >= 6);
  for (size_t k = 0; k < chunks.size(); ++k) {
    const double t = rig.seen(k);
    if (t < 0.25) CHECK(chunks[k].gripper[0] == Approx(1.0));  // from the measured opening
    if (t > 0.45) CHECK(chunks[k].gripper[0] == Approx(0.0));  // closed, and still after 0.8 s
  }
}

TEST_CASE("no chunks from a stale ARM_STATE, and the operator re-engages from the measured tool") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.1, ABS_Y, -32767);
  TeleopConfig config = base_config();
  config.exit_at_end = false;
  Rig rig(config, gamepad(s.write("stale")));
  rig.run_until(1.0);
  const size_t before = rig.rec.chunk_list.size();
  REQUIRE(before >= 8);
  rig.arm_on = false;  // the arm driver stops publishing
  rig.run_until(2.0);
  const auto& chunks = rig.rec.chunk_list;
  for (size_t k = before; k < chunks.size(); ++k) CHECK(rig.seen(k) <= 1.0 + config.state_timeout_ms * 1e-3 + 0.1 + 0.001);
  CHECK(rig.teleop->counters().stale_state > 0);
  CHECK(rig.teleop->counters().stop_chunks == 0);  // nothing to anchor a stop chunk on
  const size_t stalled = chunks.size();
  rig.arm_on = true;
  rig.run_until(2.5);
  REQUIRE(chunks.size() > stalled);
  CHECK(rig.teleop->counters().engagements == 2);
  // The first chunk after the stall starts at the measured tool (+ one step of motion): the
  // fake arm has run to the end of the last chunk meanwhile.
  CHECK(chunks[stalled].position[0][0] == Approx(chunks[stalled - 1].position[8][0] + 0.01).margin(1e-3));
}

TEST_CASE("the target never leads the measured tool by more than max_lead_m") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.1, ABS_Y, -32767);
  TeleopConfig config = base_config();
  Rig rig(config, gamepad(s.write("lead")));
  rig.arm.follow = false;  // the tool is blocked (a limit, contact)
  rig.run_until(2.0);
  const auto& chunks = rig.rec.chunk_list;
  REQUIRE(chunks.size() >= 15);
  for (const auto& c : chunks) CHECK(c.position[0][0] - 0.30 <= config.max_lead_m + 0.01 + 1e-9);
}

TEST_CASE("with clock = arm_state the teleop clock is ARM_STATE time") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.2, ABS_Y, -32767).key(1.0, BTN_TL, 0);
  TeleopConfig config = base_config();
  config.clock = "arm_state";
  Rig rig(config, gamepad(s.write("armclock")));
  rig.run_until(1.5);
  const auto& chunks = rig.rec.chunk_list;
  REQUIRE(chunks.size() >= 8);
  for (const auto& c : chunks) CHECK(c.utime == c.obs_utime);
  CHECK(rig.seen(chunks.size() - 1) <= 1.101);
  CHECK(is_hold(chunks.back()));
}

TEST_CASE("an engaged ESTOP stops the chunks, and after the release teleop starts again from the measured tool") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.1, ABS_Y, -32767);
  TeleopConfig config = base_config();
  config.exit_at_end = false;
  Rig rig(config, gamepad(s.write("estop")));
  gap::Publisher<gap::estop_t> estop_pub(rig.node, gap::channels::kEstop);
  rig.run_until(0.8);
  gap::estop_t e{};
  e.engage = true;
  e.source = "test";
  estop_pub.publish(&e);
  const size_t before = rig.rec.chunk_list.size();
  REQUIRE(before >= 6);
  rig.run_until(1.5);
  CHECK(rig.rec.chunk_list.size() <= before + 1);  // at most the tick that was already due
  CHECK(rig.teleop->counters().arm_stopped > 0);
  CHECK(!rig.teleop->engaged());
  e.engage = false;
  estop_pub.publish(&e);
  rig.run_until(2.0);
  CHECK(rig.rec.chunk_list.size() > before + 3);
  CHECK(rig.teleop->counters().engagements == 2);
}
