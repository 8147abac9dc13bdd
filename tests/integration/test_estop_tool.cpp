// gap-estop with the real processes: gap-sim (real time) + gap-servo over udpm with
// authentication on (a key made by gap-keygen; ESTOP narrowed to the sender "operator"),
// this test as the keyed "expert" streaming chunks. While the arm moves, `gap-estop` (no
// key) stops it; an unsigned `gap-estop --release` and one signed by a sender the policy does
// not allow are refused (exit 1, the arm stays stopped, AUTH_STATUS counts them); a release
// signed as "operator" releases it (exit 0) and the chunks move the arm again. Also its
// usage errors (exit 2), and that a release is never resent after someone else engaged.
#include <catch2/catch.hpp>

#include <sys/stat.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/servo_status_t.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "auth_rig.hpp"
#include "gap/auth/auth.hpp"

using namespace gap::testing;

namespace {

/// Chunks along +y at 5 cm/s from where the tool was when start() was called, at 10 Hz.
struct ChunkStream {
  ChunkStream(gap::LcmNode& node, gap::LatestSubscription<gap::arm_state_t>& s)
      : state(s), pub(node, gap::channels::kPolicyAction, 16384) {}
  Eigen::Vector3d tool() const {
    const auto* s = state.latest();
    return {s->ee_position[0], s->ee_position[1], s->ee_position[2]};
  }
  void start() {
    from = tool();
    t0 = gap::monotonic_us();
    next = 0;
  }
  /// Publishes the next chunk when it is due.
  void step() {
    const int64_t now = gap::monotonic_us();
    if (now < next) return;
    next = now + 100000;
    const gap::arm_state_t& s = *state.latest();
    const double elapsed = static_cast<double>(now - t0) * 1e-6;
    gap::action_chunk_t c{};
    c.utime = c.obs_utime = s.utime;
    c.horizon = 9;
    c.dt = 0.1;
    c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
    c.session = 11;
    c.source = "test";
    for (int i = 0; i < 9; ++i) {
      const Eigen::Vector3d p = from + Eigen::Vector3d(0.0, std::min(0.08, 0.05 * (elapsed + 0.1 * (i + 1))), 0.0);
      c.position.push_back({p.x(), p.y(), p.z()});
      c.orientation.push_back({s.ee_orientation[0], s.ee_orientation[1], s.ee_orientation[2], s.ee_orientation[3]});
      c.gripper.push_back(1.0);
    }
    pub.publish(&c);
  }
  gap::LatestSubscription<gap::arm_state_t>& state;
  gap::Publisher<gap::action_chunk_t> pub;
  Eigen::Vector3d from{0, 0, 0};
  int64_t t0 = 0, next = 0;
};

}  // namespace

TEST_CASE("gap-estop: an unsigned engage stops the arm and only a release signed by an allowed sender releases it", "[auth][estop][processes]") {
  AuthKeyDir keys("estop");
  const std::string url = hw_url(31);
  const std::string policy = "key_file=" + keys.key +
                             ";status_ms=200;channel.POLICY_ACTION=expert;channel.ARM_COMMAND=servo;channel.ESTOP=operator";
  auto log = [&](const std::string& name) { return keys.file(name + ".log"); };
  auto sim = spawn_env({kBin + "gap-sim", "--config", kSrc + "config/sim.toml", "--lcm-url", url, "--set",
                        "camera.enabled=false", "--set", "sim.clock=\"realtime\""},
                       log("sim"), auth_env(policy, "sim"));
  // A 1 s watchdog: a held-back ARM_STATE on a loaded VM is not this test's subject.
  auto servo = spawn_env({kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", url, "--set",
                          "servo.watchdog_ms=1000"},
                         log("servo"), auth_env(policy, "servo"));

  auto parsed = gap::auth::Policy::parse(policy);
  parsed.status_us = 0;
  auto ctx = std::make_shared<gap::auth::Context>(parsed, std::make_shared<gap::auth::KeyRing>(keys.key, parsed.grace_us),
                                                  "expert");
  gap::LcmNode node(url, ctx);
  gap::LatestSubscription<gap::arm_state_t> state(node, gap::channels::kArmState);
  gap::LatestSubscription<gap::servo_status_t> status(node, gap::channels::kServoStatus);
  AuthStatusBook book(node);
  ChunkStream chunks(node, state);
  REQUIRE(chunks.pub.signs());
  auto pump = [&] { node.handle_for(10); };
  auto spin = [&](double s) {
    const int64_t end = gap::monotonic_us() + static_cast<int64_t>(s * 1e6);
    while (gap::monotonic_us() < end) pump();
  };
  auto spin_until = [&](const std::function<bool()>& pred, double s) {
    const int64_t end = gap::monotonic_us() + static_cast<int64_t>(s * 1e6);
    while (gap::monotonic_us() < end && !pred()) pump();
    return pred();
  };
  auto in_estop = [&] { return status.latest()->state == +gap::servo_status_t::STATE_ESTOP; };
  const bool up = spin_until([&] { return state.latest() != nullptr && status.latest() != nullptr && book.heard("servo"); }, 90);
  INFO("sim:\n" << hw_read(log("sim")) << "\nservo:\n" << hw_read(log("servo")));
  REQUIRE(up);

  // The keyed expert moves the arm; while it keeps streaming, gap-estop (no key) stops it.
  chunks.start();
  spin_until([&] {
    chunks.step();
    return (chunks.tool() - chunks.from).norm() > 0.01;
  }, 20);
  const double moving = (chunks.tool() - chunks.from).norm();
  CHECK(moving > 0.01);
  const int64_t t_engage = gap::monotonic_us();
  const ToolRun engage = run_pumping({kBin + "gap-estop", "--lcm-url", url, "--reason", "test"}, log("engage"), child_env(),
                                     [&] {
                                       chunks.step();
                                       pump();
                                     });
  const double engage_s = static_cast<double>(gap::monotonic_us() - t_engage) * 1e-6;
  INFO("gap-estop: " << engage.output);
  CHECK(engage.code == 0);
  CHECK_THAT(engage.output, Catch::Contains("sent 20 times") && Catch::Contains("gap-servo in ESTOP") &&
                                Catch::Contains("ARM_STATE FAULT_ESTOP"));
  CHECK(in_estop());
  // Stopped: the chunks keep coming, the tool stays where it is.
  const Eigen::Vector3d stopped_at = chunks.tool();
  spin_until([&] {
    chunks.step();
    return false;
  }, 1.0);
  const double after_stop = (chunks.tool() - stopped_at).norm();
  CHECK(after_stop < 0.002);

  // Refused releases: unsigned, and signed by a key holder the policy does not allow on ESTOP.
  // Each one's AUTH_STATUS counts (status_ms 200) are taken after it, against the ones before.
  auto counts = [&] {
    spin(0.5);
    return std::make_pair(book.of("servo"), book.of("sim"));
  };
  const auto after_engage = counts();
  const ToolRun unsigned_release =
      run_pumping({kBin + "gap-estop", "--release", "--wait", "1.5", "--lcm-url", url}, log("release1"), child_env(), pump);
  INFO(unsigned_release.output);
  CHECK(unsigned_release.code == 1);
  CHECK_THAT(unsigned_release.output, Catch::Contains("a release needs --key"));
  CHECK(in_estop());
  const auto after_unsigned = counts();
  const ToolRun intruder = run_pumping({kBin + "gap-estop", "--release", "--key", keys.key, "--sender", "intruder",
                                        "--wait", "1.5", "--lcm-url", url},
                                       log("release2"), child_env(), pump);
  INFO(intruder.output);
  CHECK(intruder.code == 1);
  CHECK_THAT(intruder.output, Catch::Contains("signed as 'intruder'") && Catch::Contains("still stopped"));
  CHECK(in_estop());
  const auto after_intruder = counts();

  // The operator's signed release.
  const ToolRun release = run_pumping({kBin + "gap-estop", "--release", "--key", keys.key, "--sender", "operator",
                                       "--lcm-url", url},
                                      log("release3"), child_env(), pump);
  INFO(release.output);
  CHECK(release.code == 0);
  CHECK_THAT(release.output, Catch::Contains("released"));
  CHECK_FALSE(in_estop());
  chunks.start();
  spin_until([&] {
    chunks.step();
    return (chunks.tool() - chunks.from).norm() > 0.01;
  }, 20);
  const double moved_again = (chunks.tool() - chunks.from).norm();
  CHECK(moved_again > 0.01);

  const auto after_release = counts();
  std::printf("gap-estop: moving %.4f m; engage run %.2f s, then %.4f m in 1 s of chunks; moved %.4f m after the release\n"
              "  %s\n  %s\n",
              moving, engage_s, after_stop, moved_again, auth_line(after_release.first).c_str(),
              auth_line(after_release.second).c_str());
  // Both receivers of ESTOP (gap-servo, gap-sim) took the unsigned engages as fail-safe and
  // counted each refused release by its reason.
  auto check_counts = [](const gap::auth_status_t& engaged, const gap::auth_status_t& unsigned_done,
                         const gap::auth_status_t& intruder_done, const gap::auth_status_t& released) {
    INFO(engaged.sender);
    CHECK(engaged.fail_safe_accepted >= 1);
    CHECK(unsigned_done.rejected_unsigned - engaged.rejected_unsigned >= 1);
    CHECK(unsigned_done.fail_safe_accepted == engaged.fail_safe_accepted);
    CHECK(intruder_done.rejected_sender - unsigned_done.rejected_sender >= 1);
    CHECK(released.messages_verified > intruder_done.messages_verified);
  };
  check_counts(after_engage.first, after_unsigned.first, after_intruder.first, after_release.first);
  check_counts(after_engage.second, after_unsigned.second, after_intruder.second, after_release.second);
  CHECK(servo->stop(SIGTERM, 20) == 0);
  CHECK(sim->stop(SIGTERM, 20) == 0);
}

TEST_CASE("gap-estop: usage errors exit 2 with one line", "[estop]") {
  AuthKeyDir keys("estop-usage");
  const std::string url = "memq://";
  auto run = [&](const std::string& args) { return run_process(kBin + "gap-estop " + args + " --lcm-url " + url); };
  const std::string open_key = keys.file("open.key");
  std::filesystem::copy_file(keys.key, open_key);
  ::chmod(open_key.c_str(), 0644);
  auto r = run("--release --key " + open_key);
  CHECK(r.code == 2);
  CHECK_THAT(r.output, Catch::Contains("chmod 600"));
  r = run("--release --key " + keys.file("none.key"));
  CHECK(r.code == 2);
  CHECK_THAT(r.output, Catch::Contains("none.key"));
  r = run("--release --key " + keys.key + " --sender 'not ok'");
  CHECK(r.code == 2);
  CHECK_THAT(r.output, Catch::Contains("not a sender id"));
  r = run("--release --sender operator");
  CHECK(r.code == 2);
  CHECK_THAT(r.output, Catch::Contains("--key"));
  r = run("--rate 0");
  CHECK(r.code == 2);
  CHECK_THAT(r.output, Catch::Contains("--rate"));
  // Nothing listens on memq:// in another process: the engage goes out, unconfirmed (exit 0);
  // a release cannot be confirmed (exit 1).
  r = run("--duration 0.1");
  CHECK(r.code == 0);
  CHECK_THAT(r.output, Catch::Contains("not confirmed"));
  r = run("--release --wait 0.2");
  CHECK(r.code == 1);
  CHECK_THAT(r.output, Catch::Contains("nothing on the bus confirms it"));
}

TEST_CASE("gap-estop: a release is not resent once someone else engages", "[estop]") {
  // No stack on this URL: the release is never confirmed, so gap-estop would resend it every
  // 0.25 s for --wait; an engage from someone else 0.5 s in must end that at once.
  const std::string url = hw_url(33);
  const std::string log = hw_scratch("estop-interrupt").string() + "/release.log";
  gap::LcmNode node(url, nullptr);
  gap::QueuedSubscription<gap::estop_t> bus(node, gap::channels::kEstop, 1000);
  gap::Publisher<gap::estop_t> other(node, gap::channels::kEstop);
  int64_t engaged_at = 0, releases_after = 0, releases_before = 0;
  const int64_t t0 = gap::monotonic_us();
  const ToolRun r = run_pumping({kBin + "gap-estop", "--release", "--wait", "3", "--lcm-url", url}, log, child_env(), [&] {
    node.handle_for(10);
    gap::estop_t e{};
    while (bus.pop_into(&e))
      if (!e.engage) ++(engaged_at == 0 ? releases_before : releases_after);
    if (engaged_at == 0 && releases_before > 0 && gap::monotonic_us() - t0 > 500000) {
      gap::estop_t stop{};
      stop.engage = true;
      stop.source = "test-operator";
      stop.reason = "test";
      other.publish(&stop);
      engaged_at = gap::monotonic_us();
    }
  });
  // A release already in flight when the engage was sent may still arrive.
  const int64_t end = gap::monotonic_us() + 300000;
  while (gap::monotonic_us() < end) {
    node.handle_for(10);
    gap::estop_t e{};
    while (bus.pop_into(&e))
      if (!e.engage) ++releases_after;
  }
  INFO(r.output);
  CHECK(r.code == 1);
  CHECK_THAT(r.output, Catch::Contains("an ESTOP engage from test-operator arrived meanwhile; not releasing"));
  CHECK(engaged_at > 0);
  CHECK(releases_before >= 1);
  CHECK(releases_after <= 1);
  std::printf("gap-estop: %lld releases before someone else's engage, %lld after\n", static_cast<long long>(releases_before),
              static_cast<long long>(releases_after));
}
