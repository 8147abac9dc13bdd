// Authenticated channels with the real binaries: gap-launch starts gap-sim + gap-servo from a
// launch file with an [auth] table (the policy and each child's sender id go to the children
// through the environment). Over udpm, from this test process: chunks without the key do not
// move the arm, a keyed sender does, an unkeyed ESTOP engage stops it, an unkeyed release
// does not release it, a keyed one does; the servo's AUTH_STATUS counts the rejections.
// Also: [auth] validation in launch files.
#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/auth_status_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/servo_status_t.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/tools/launch_spec.hpp"

namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/gap-test-auth-proc-XXXXXX";
    path = mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

std::string launch_text(const std::string& url, const std::string& key_file, const std::string& auth_extra = "") {
  const std::string src = std::string(GAP_SOURCE_DIR) + "/";
  return "[launch]\nname = \"auth\"\nlcm_url = \"" + url + "\"\n\n[auth]\nkey_file = \"" + key_file +
         "\"\nstatus_ms = 200\n" + auth_extra +
         "channels = { POLICY_ACTION = [\"expert\"], ARM_COMMAND = [\"servo\"] }\n\n"
         "[[process]]\nname = \"sim\"\ncommand = \"gap-sim\"\nargs = [\"--config\", \"" +
         src + "config/sim.toml\", \"--set\", \"camera.enabled=false\", \"--set\", \"sim.clock=\\\"realtime\\\"\"]\n"
         "ready_channel = \"ARM_STATE\"\n\n"
         "[[process]]\nname = \"servo\"\ncommand = \"gap-servo\"\nargs = [\"--config\", \"" +
         src + "config/servo.toml\"]\nafter = [\"sim\"]\nready_channel = \"SERVO_STATUS\"\n";
}

std::string launch_error(const std::string& text) {
  try {
    gap::tools::parse_launch_text(text, "t.toml");
  } catch (const gap::tools::LaunchError& e) {
    return e.what();
  }
  return "no error";
}

// Handles messages until `done` or the deadline; false on timeout.
bool pump_until(gap::LcmNode& node, double seconds, const std::function<bool()>& done) {
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
  while (gap::monotonic_us() < deadline) {
    node.handle_for(20);
    if (done()) return true;
  }
  return false;
}

}  // namespace

TEST_CASE("launch files: [auth] is validated and handed to every child with its sender id", "[auth][launch]") {
  TempDir dir;
  const std::string key = dir.file("robot.key");
  gap::auth::write_key_file(key, gap::auth::generate_key(3));
  const auto spec = gap::tools::parse_launch_text(launch_text("memq://", key), "t.toml");
  REQUIRE(spec.processes.size() == 2);
  for (const auto& p : spec.processes) {
    INFO(p.name);
    REQUIRE(p.env.count("GAP_AUTH") == 1);
    CHECK(p.env.at("GAP_AUTH_SENDER") == p.name);
    const auto policy = gap::auth::Policy::parse(p.env.at("GAP_AUTH"));
    CHECK(policy.key_file == key);
    CHECK(policy.status_us == 200000);
    CHECK(policy.find("POLICY_ACTION")->senders == std::vector<std::string>{"expert"});
    CHECK(policy.find("ESTOP")->senders == std::vector<std::string>{"*"});
  }
  // Without [auth]: nothing is added.
  std::string plain = launch_text("memq://", key);
  plain = plain.substr(0, plain.find("[auth]")) + plain.substr(plain.find("[[process]]"));
  for (const auto& p : gap::tools::parse_launch_text(plain, "t.toml").processes) CHECK(p.env.count("GAP_AUTH") == 0);

  ::chmod(key.c_str(), 0644);
  CHECK_THAT(launch_error(launch_text("memq://", key)), Catch::Contains("[auth]") && Catch::Contains("chmod 600"));
  ::chmod(key.c_str(), 0600);
  CHECK_THAT(launch_error(launch_text("memq://", dir.file("none.key"))), Catch::Contains("gap-keygen"));
  CHECK_THAT(launch_error(launch_text("memq://", key, "colour = 1\n")), Catch::Contains("unknown key 'colour'"));
  CHECK_THAT(launch_error(launch_text("memq://", key, "window_ms = 0\n")), Catch::Contains("window_ms"));
  std::string bad_sender = launch_text("memq://", key);
  bad_sender.replace(bad_sender.find("[\"expert\"]"), 10, "[\"not ok\"]");
  CHECK_THAT(launch_error(bad_sender), Catch::Contains("sender 'not ok'"));
}

TEST_CASE("processes: with [auth] only keyed senders move the arm or release an ESTOP and an unkeyed ESTOP engage stops it", "[auth][processes]") {
  TempDir dir;
  const std::string key = dir.file("robot.key");
  gap::auth::write_key_file(key, gap::auth::generate_key(1));
  const std::string url =
      "udpm://239.255.76.67:" + std::to_string(8300 + ::getpid() % 150) + "?ttl=0&recv_buf_size=8388608";
  const std::string launch_file = dir.file("auth.toml");
  std::ofstream(launch_file) << launch_text(url, key);

  gap::ChildSpec ls;
  ls.argv = {std::string(GAP_BINARY_DIR) + "/bin/gap-launch", launch_file, "--no-health"};
  ls.output = dir.file("launch.log");
  ls.stdin_null = true;
  ls.death_signal = SIGTERM;
  gap::ChildProcess launch(ls);

  // The keyed sender: this test process as "expert" (allowed on POLICY_ACTION; ESTOP: anyone
  // with the key). The attacker: a node without authentication on the same bus.
  const auto policy =
      gap::auth::Policy::parse("key_file=" + key + ";status_ms=0;channel.POLICY_ACTION=expert;channel.ARM_COMMAND=servo");
  auto ctx = std::make_shared<gap::auth::Context>(policy, std::make_shared<gap::auth::KeyRing>(key, policy.grace_us),
                                                  "expert");
  gap::LcmNode keyed(url, ctx);
  gap::LcmNode attacker(url, nullptr);
  gap::LatestSubscription<gap::arm_state_t> state(keyed, gap::channels::kArmState);
  gap::LatestSubscription<gap::servo_status_t> servo_status(keyed, gap::channels::kServoStatus);
  gap::QueuedSubscription<gap::auth_status_t> auth_status(keyed, gap::channels::kAuthStatus, 1000);
  gap::auth_status_t servo_auth{};
  bool heard_servo_auth = false;
  auto drain_auth = [&] {
    while (!auth_status.empty()) {
      if (auth_status.front().sender == "servo") {
        servo_auth = auth_status.front();
        heard_servo_auth = true;
      }
      auth_status.pop();
    }
  };
  gap::Publisher<gap::action_chunk_t> keyed_chunks(keyed, gap::channels::kPolicyAction, 16384);
  gap::Publisher<gap::estop_t> keyed_estop(keyed, gap::channels::kEstop);
  gap::Publisher<gap::action_chunk_t> bad_chunks(attacker, gap::channels::kPolicyAction, 16384);
  gap::Publisher<gap::estop_t> bad_estop(attacker, gap::channels::kEstop);
  REQUIRE(keyed_chunks.signs());
  REQUIRE_FALSE(bad_chunks.signs());

  REQUIRE(pump_until(keyed, 90, [&] {
    drain_auth();
    return state.latest() != nullptr && servo_status.latest() != nullptr && heard_servo_auth;
  }));
  auto tool = [&] {
    const auto* s = state.latest();
    return Eigen::Vector3d(s->ee_position[0], s->ee_position[1], s->ee_position[2]);
  };
  // A chunk along +y at 5 cm/s from `start` (elapsed_s into the motion), at most 8 cm.
  auto chunk_towards = [&](const Eigen::Vector3d& start, double elapsed_s) {
    gap::action_chunk_t c{};
    c.num_joints = 0;
    const gap::arm_state_t& s = *state.latest();
    c.utime = c.obs_utime = s.utime;
    c.horizon = 9;
    c.dt = 0.1;
    c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
    c.session = 7;
    c.source = "test";
    for (int i = 0; i < 9; ++i) {
      const Eigen::Vector3d p = start + Eigen::Vector3d(0.0, std::min(0.08, 0.05 * (elapsed_s + 0.1 * (i + 1))), 0.0);
      c.position.push_back({p.x(), p.y(), p.z()});
      c.orientation.push_back({s.ee_orientation[0], s.ee_orientation[1], s.ee_orientation[2], s.ee_orientation[3]});
      c.gripper.push_back(1.0);
    }
    return c;
  };
  // Streams chunks at 10 Hz for `seconds` from `pub`, aiming 8 cm from the start.
  auto stream = [&](gap::Publisher<gap::action_chunk_t>& pub, double seconds) {
    const Eigen::Vector3d start = tool();
    const int64_t t0 = gap::monotonic_us();
    const int64_t end = t0 + static_cast<int64_t>(seconds * 1e6);
    int64_t next = 0;
    while (gap::monotonic_us() < end) {
      if (gap::monotonic_us() >= next) {
        auto c = chunk_towards(start, static_cast<double>(gap::monotonic_us() - t0) * 1e-6);
        pub.publish(&c);
        next = gap::monotonic_us() + 100000;
      }
      keyed.handle_for(10);
      attacker.handle_pending();
      drain_auth();
    }
    return (tool() - start).norm();
  };

  const double moved_unkeyed = stream(bad_chunks, 1.5);
  CHECK(moved_unkeyed < 0.002);
  const double moved_keyed = stream(keyed_chunks, 1.5);
  CHECK(moved_keyed > 0.03);

  gap::estop_t e{};
  e.source = "test";
  e.reason = "test";
  e.engage = true;
  bad_estop.publish(&e);  // fail-safe: anyone may stop the arm
  CHECK(pump_until(keyed, 10, [&] { return servo_status.latest()->state == +gap::servo_status_t::STATE_ESTOP; }));
  e.engage = false;
  for (int i = 0; i < 5; ++i) bad_estop.publish(&e);
  pump_until(keyed, 1.0, [] { return false; });
  CHECK(servo_status.latest()->state == +gap::servo_status_t::STATE_ESTOP);
  keyed_estop.publish(&e);
  CHECK(pump_until(keyed, 10, [&] { return servo_status.latest()->state != +gap::servo_status_t::STATE_ESTOP; }));

  std::printf("auth processes: tool moved %.4f m unkeyed, %.4f m keyed; servo AUTH_STATUS: verified %lld, "
              "signed %lld, rejected unsigned %lld bad MAC %lld replay %lld stale %lld sender %lld, fail-safe %lld\n",
              moved_unkeyed, moved_keyed, static_cast<long long>(servo_auth.messages_verified),
              static_cast<long long>(servo_auth.messages_signed), static_cast<long long>(servo_auth.rejected_unsigned),
              static_cast<long long>(servo_auth.rejected_bad_mac), static_cast<long long>(servo_auth.rejected_replay),
              static_cast<long long>(servo_auth.rejected_stale), static_cast<long long>(servo_auth.rejected_sender),
              static_cast<long long>(servo_auth.fail_safe_accepted));
  // The servo counted what it refused (unsigned chunks and releases).
  CHECK(pump_until(keyed, 5, [&] {
    drain_auth();
    return servo_auth.rejected_unsigned >= 10 + 5;
  }));
  CHECK(servo_auth.fail_safe_accepted >= 1);
  CHECK(servo_auth.messages_verified >= 10);
  CHECK(servo_auth.messages_signed > 1000);  // ARM_COMMAND at the sim's rate
  CHECK(servo_auth.key_id == 1);
  CHECK(servo_status.latest()->chunks_rejected >= 10);  // SERVO_STATUS shows them too
  CHECK(launch.stop(SIGTERM, 20.0) == 0);
  std::ifstream log(dir.file("launch.log"));
  const std::string log_text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  INFO(log_text);
  CHECK_THAT(log_text, Catch::Contains("auth: on as 'servo'"));
}
