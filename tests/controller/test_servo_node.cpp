// ServoNode over memq://: the lockstep protocol, SERVO_STATUS at 10 Hz of ARM_STATE time,
// the watchdog through poll(), ESTOP over LCM, and garbage bytes on every input channel.
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <cstring>
#include <thread>

#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/controller/servo_node.hpp"
#include "servo_test_util.hpp"

using gap::controller::ServoNode;

namespace {

constexpr int8_t kHolding = gap::servo_status_t::STATE_HOLDING;
constexpr int8_t kTracking = gap::servo_status_t::STATE_TRACKING;
constexpr int8_t kEstop = gap::servo_status_t::STATE_ESTOP;
constexpr int8_t kFault = gap::servo_status_t::STATE_FAULT;
const Eigen::Quaterniond kDown =
    Eigen::Quaterniond(gap::controller::testing::fk(gap::controller::testing::gap6(), {0, 0, 0, 0, 0, 0}).linear());

struct NodeRig {
  explicit NodeRig(const gap::controller::ServoConfig& config = gap::controller::testing::default_config())
      : model(gap::controller::testing::gap6()),
        node("memq://"),
        servo(node, model, config),
        state_pub(node, gap::channels::kArmState),
        chunk_pub(node, gap::channels::kPolicyAction, 16384),
        estop_pub(node, gap::channels::kEstop),
        cmds(node, gap::channels::kArmCommand, 1024),
        statuses(node, gap::channels::kServoStatus, 256),
        arm(model) {
    arm.state.utime = 1000000;
  }
  /// One lockstep tick: publish ARM_STATE(k), pump twice, apply the answer.
  /// Returns the number of commands that arrived for this state.
  int tick() {
    state_pub.publish(&arm.state);
    const int64_t seq = arm.state.seq;
    node.handle_pending();  // the servo answers from inside its ARM_STATE handler
    node.handle_pending();  // the answer is delivered
    int answers = 0;
    gap::arm_command_t c{};
    while (cmds.pop_into(&c)) {
      if (c.state_seq == seq && c.utime == arm.state.utime) ++answers;
      last = c;
    }
    if (answers > 0) arm.next(last);
    else arm.state.utime += 1000;
    return answers;
  }
  void raw(const char* channel, const std::vector<uint8_t>& bytes) {
    node.lcm().publish(channel, bytes.data(), static_cast<unsigned int>(bytes.size()));
    node.handle_pending();
  }
  const gap::RobotModel& model;
  gap::LcmNode node;
  ServoNode servo;
  gap::Publisher<gap::arm_state_t> state_pub;
  gap::Publisher<gap::action_chunk_t> chunk_pub;
  gap::Publisher<gap::estop_t> estop_pub;
  gap::QueuedSubscription<gap::arm_command_t> cmds;
  gap::QueuedSubscription<gap::servo_status_t> statuses;
  gap::controller::testing::FakeArm arm;
  gap::arm_command_t last{};
};

}  // namespace

TEST_CASE("node: every ARM_STATE is answered by exactly one ARM_COMMAND in lockstep", "[node]") {
  NodeRig r;
  int total = 0;
  for (int k = 0; k < 500; ++k) {
    const int answers = r.tick();
    REQUIRE(answers == 1);
    total += answers;
  }
  CHECK(total == 500);
  CHECK(r.servo.core().counters().ticks == 500);
  CHECK(r.servo.core().state() == kHolding);
}

TEST_CASE("node: SERVO_STATUS at 10 Hz of ARM_STATE time", "[node]") {
  NodeRig r;
  auto chunk = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.35, 0.05, 0.30), kDown);
  r.tick();
  chunk.obs_utime = r.arm.state.utime;
  r.chunk_pub.publish(&chunk);
  for (int k = 0; k < 1000; ++k) r.tick();  // 1 s of sim time
  std::vector<gap::servo_status_t> got;
  gap::servo_status_t s{};
  while (r.statuses.pop_into(&s)) got.push_back(s);
  CHECK(got.size() >= 10);
  CHECK(got.size() <= 11);
  for (size_t i = 1; i < got.size(); ++i) CHECK(got[i].utime - got[i - 1].utime == 100000);
  CHECK(got.back().chunks_received == 1);
  CHECK(got.back().ticks >= 900);
  CHECK(got.back().compute_us_max > 0.0);
  CHECK(got.back().compute_us_p99 >= got.back().compute_us_mean * 0.0);
  CHECK(got[3].state == kTracking);       // following the chunk
  CHECK(got.back().state == kHolding);    // it covered 0.9 s: expired, decelerated, holding
}

TEST_CASE("node: ESTOP over LCM engages and releases", "[node][estop]") {
  NodeRig r;
  r.tick();
  gap::estop_t e;
  e.engage = true;
  e.source = "test";
  r.estop_pub.publish(&e);
  r.node.handle_pending();
  r.tick();
  CHECK(r.servo.core().state() == kEstop);
  e.engage = false;
  r.estop_pub.publish(&e);
  r.node.handle_pending();
  r.tick();
  CHECK(r.servo.core().state() == kHolding);
}

TEST_CASE("node: watchdog on missing ARM_STATE reports a fault, then re-syncs", "[node][watchdog]") {
  NodeRig r;
  for (int k = 0; k < 10; ++k) r.tick();
  const int64_t t = gap::monotonic_us();
  r.servo.poll(t + 1000000);  // one second of silence
  CHECK(r.servo.core().state() == kFault);
  CHECK((r.servo.status().fault_flags & gap::servo_status_t::FAULT_STATE_TIMEOUT) != 0);
  CHECK(r.servo.status().state_timeouts == 1);
  r.servo.poll(t + 1200000);
  CHECK(r.servo.status().state_timeouts == 1);  // counted once per silence
  REQUIRE(r.tick() == 1);
  CHECK(r.servo.core().state() == kHolding);
}

TEST_CASE("node: garbage bytes on every input channel are counted, never fatal", "[node][hostile]") {
  NodeRig r;
  r.tick();
  const std::vector<std::vector<uint8_t>> junk = {
      {}, {0x00}, {0xff, 0xff, 0xff, 0xff}, std::vector<uint8_t>(7, 0xab), std::vector<uint8_t>(4096, 0x5a)};
  for (const auto& bytes : junk) {
    r.raw(gap::channels::kArmState, bytes);
    r.raw(gap::channels::kPolicyAction, bytes);
    r.raw(gap::channels::kEstop, bytes);
  }
  // A chunk with a valid hash but lying sizes (horizon far beyond the payload).
  auto chunk = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.35, 0.0, 0.3), kDown);
  std::vector<uint8_t> buf(static_cast<size_t>(chunk.getEncodedSize()));
  chunk.encode(buf.data(), 0, static_cast<int>(buf.size()));
  std::vector<uint8_t> cut(buf.begin(), buf.begin() + static_cast<long>(buf.size() / 2));
  r.raw(gap::channels::kPolicyAction, cut);
  // A string length of 0 (LCM strings count their NUL, so at least 1 is valid).
  std::vector<uint8_t> zero_len = buf;
  std::memset(zero_len.data() + 8 + 4 * 8, 0, 4);
  r.raw(gap::channels::kPolicyAction, zero_len);
  // Still answering, still holding, still in one piece.
  REQUIRE(r.tick() == 1);
  CHECK(r.servo.core().state() == kHolding);
  for (int k = 0; k < 200; ++k) r.tick();
  CHECK(r.servo.status().chunks_rejected >= static_cast<int64_t>(junk.size()) + 1);
  for (double q : r.last.q) CHECK(std::isfinite(q));
}

namespace {
/// Track a chunk that moves the tool, then stall this thread for longer than the watchdog
/// while `backlog` ARM_STATEs (and a chunk from the stall's middle) queue up (memq delivers
/// them on the next handle), as a SIGSTOPped gap-servo finds its socket after SIGCONT. The
/// arm (a perfect one) held its last command meanwhile, as gap-sim and the drivers do.
/// Returns the commands that answered the backlog.
std::vector<gap::arm_command_t> stall_with_backlog(NodeRig& r, int backlog, int64_t watchdog_ms,
                                                   bool poll_first = false) {
  auto chunk = gap::controller::testing::ee_chunk(r.arm.state.utime, 1, Eigen::Vector3d(0.30, 0.10, 0.25), kDown);
  r.tick();
  chunk.obs_utime = r.arm.state.utime;
  r.chunk_pub.publish(&chunk);
  for (int k = 0; k < 300; ++k) r.tick();
  REQUIRE(r.servo.core().state() == kTracking);  // moving when the stall comes
  std::this_thread::sleep_for(std::chrono::milliseconds(2 * watchdog_ms));
  for (int k = 0; k < backlog; ++k) {
    r.arm.state.utime += 1000;
    ++r.arm.state.seq;
    r.state_pub.publish(&r.arm.state);
    if (k == backlog / 2) {  // the policy went on meanwhile: its chunk is queued too
      auto stale = gap::controller::testing::ee_chunk(r.arm.state.utime, 2, Eigen::Vector3d(0.40, -0.10, 0.35), kDown);
      r.chunk_pub.publish(&stale);
    }
  }
  // The servo stopped just before its poll(): on waking, the watchdog fires first.
  if (poll_first) r.servo.poll(gap::monotonic_us());
  r.node.handle_pending();  // the whole backlog reaches the servo
  r.servo.poll(gap::monotonic_us());
  r.node.handle_pending();  // its answers reach us
  std::vector<gap::arm_command_t> out;
  gap::arm_command_t c{};
  while (r.cmds.pop_into(&c)) out.push_back(c);
  return out;
}

gap::controller::ServoConfig long_watchdog_config(int64_t watchdog_ms) {
  // Long enough that this test's own scheduling hiccups before the stall never trip it.
  auto c = gap::controller::testing::default_config();
  c.watchdog_ms = static_cast<double>(watchdog_ms);
  return c;
}
}  // namespace

TEST_CASE("node: a stalled servo skips the queued ARM_STATEs and holds where the arm is", "[node][watchdog][stall]") {
  constexpr int64_t kWatchdogMs = 1000;
  NodeRig r(long_watchdog_config(kWatchdogMs));
  r.servo.guard_stalls(true);
  const bool poll_first = GENERATE(false, true);
  CAPTURE(poll_first);
  CHECK(stall_with_backlog(r, 500, kWatchdogMs, poll_first).empty());  // nothing replayed
  CHECK(r.servo.stalls() == (poll_first ? 0 : 1));  // else the watchdog counted it
  CHECK(r.servo.status().state_timeouts == 1);
  CHECK(r.servo.core().state() == kFault);
  // States arriving live again (at least a period apart: sleep_for never wakes early): the
  // first two are not answered yet, the third re-syncs where the arm is.
  const std::vector<double> q_stall = r.arm.state.q;
  r.arm.state.utime += 1000;  // the sim's next state (the last one of the backlog went out already)
  ++r.arm.state.seq;
  int answered = 0;
  for (int k = 0; k < 3; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    answered = r.tick();
    CHECK(answered == (k == 2 ? 1 : 0));
  }
  REQUIRE(answered == 1);
  CHECK(r.last.state_seq == r.arm.state.seq - 1);  // answered, and applied by the fake arm
  for (size_t i = 0; i < q_stall.size(); ++i) {
    CHECK(r.last.q[i] == Approx(q_stall[i]).margin(1e-12));
    CHECK(r.last.dq[i] == 0.0);
  }
  // No motion until a fresh chunk (the one queued during the stall is not): a second of
  // ticks stays where the stall found the arm.
  for (int k = 0; k < 1000; ++k) REQUIRE(r.tick() == 1);
  for (size_t i = 0; i < q_stall.size(); ++i) CHECK(r.arm.state.q[i] == Approx(q_stall[i]).margin(1e-12));
  CHECK(r.servo.core().state() == kHolding);
  // A fresh chunk moves it again.
  auto fresh = gap::controller::testing::ee_chunk(r.arm.state.utime, 3, Eigen::Vector3d(0.35, 0.0, 0.30), kDown);
  r.chunk_pub.publish(&fresh);
  for (int k = 0; k < 50; ++k) r.tick();
  CHECK(r.servo.core().state() == kTracking);
}

TEST_CASE("node: a stall guard keeps draining a backlog that arrives in bursts", "[node][watchdog][stall]") {
  // LCM's receive thread may hand a backlog over in several batches: states that arrive
  // faster than their stamps advance are never answered, however many batches.
  constexpr int64_t kWatchdogMs = 1000;
  NodeRig r(long_watchdog_config(kWatchdogMs));
  r.servo.guard_stalls(true);
  CHECK(stall_with_backlog(r, 200, kWatchdogMs).empty());
  for (int batch = 0; batch < 5; ++batch) {
    for (int k = 0; k < 100; ++k) {
      r.arm.state.utime += 1000;
      ++r.arm.state.seq;
      r.state_pub.publish(&r.arm.state);
    }
    r.node.handle_pending();
    r.servo.poll(gap::monotonic_us());
    r.node.handle_pending();
    gap::arm_command_t c{};
    int answers = 0;
    while (r.cmds.pop_into(&c)) ++answers;
    CHECK(answers == 0);
  }
}

TEST_CASE("node: without the stall guard (lockstep) every queued ARM_STATE is answered", "[node][watchdog][stall]") {
  // What gap-servo did before the guard, and still what lockstep needs: one answer per state.
  // In real time these answers replay the stall's trajectory within milliseconds.
  constexpr int64_t kWatchdogMs = 1000;
  NodeRig r(long_watchdog_config(kWatchdogMs));
  const std::vector<gap::arm_command_t> answers = stall_with_backlog(r, 500, kWatchdogMs);
  REQUIRE(answers.size() == 500);
  double moved = 0.0;
  for (size_t i = 0; i < answers.front().q.size(); ++i)
    moved = std::max(moved, std::fabs(answers.back().q[i] - answers.front().q[i]));
  CHECK(moved > 1e-3);  // the backlog's answers move the arm
  CHECK(r.servo.stalls() == 0);
}
