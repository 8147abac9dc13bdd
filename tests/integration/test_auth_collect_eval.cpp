// gap-collect --live and gap-eval --live with authentication on under a narrowed policy
// (POLICY_ACTION only from "expert" / "infer", ARM_COMMAND only from "servo", SIM_CONTROL only
// from "collect" / "eval"), with a key made by gap-keygen:
//   - gap-launch runs gap-sim + gap-servo + gap-expert with that [auth] table; gap-collect
//     --live as "collect" records a successful episode; a gap-collect without the key and one
//     with the key as a sender the policy does not allow on SIM_CONTROL ("teleop") are refused
//     (gap-sim never answers their reset: exit 1, and no episode of their seed starts);
//     gap-sim's AUTH_STATUS counts them by reason;
//   - gap-eval --live as "eval" (its generated launch file carries the policy as [auth], so
//     each process signs as its own name) evaluates the expert to success while this test,
//     without the key, floods the stack with chunks and SIM_CONTROL resets, and with the key
//     as "teleop" sends chunks: the rollout is undisturbed, the servo and the sim count them;
//   - gap-eval --live with a (synthetic) checkpoint: gap-infer signs as "infer", the servo
//     verifies its chunks and refuses none.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/servo_status_t.hpp>
#include <gap/sim_control_t.hpp>
#include <gap/sim_task_t.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "auth_rig.hpp"
#include "gap/auth/auth.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"

using namespace gap::testing;
namespace fs = std::filesystem;

namespace {

const char* kChannels = "channel.POLICY_ACTION=expert,infer;channel.ARM_COMMAND=servo;channel.SIM_CONTROL=collect,eval";

std::string policy_for(const std::string& key) { return "key_file=" + key + ";status_ms=200;" + kChannels; }

/// The same policy as a launch file's [auth] table.
std::string auth_table(const std::string& key) {
  return "[auth]\nkey_file = \"" + key +
         "\"\nstatus_ms = 200\nchannels = { POLICY_ACTION = [\"expert\", \"infer\"], ARM_COMMAND = [\"servo\"], "
         "SIM_CONTROL = [\"collect\", \"eval\"] }\n";
}

/// A chunk that would drive the tool 20 cm up, from the newest state (the attacker's).
gap::action_chunk_t hostile_chunk(const gap::arm_state_t& s) {
  gap::action_chunk_t c{};
  c.utime = c.obs_utime = s.utime;
  c.horizon = 5;
  c.dt = 0.1;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  c.session = 99;
  c.source = "attacker";
  for (int i = 0; i < 5; ++i) {
    c.position.push_back({s.ee_position[0], s.ee_position[1], s.ee_position[2] + 0.2});
    c.orientation.push_back({s.ee_orientation[0], s.ee_orientation[1], s.ee_orientation[2], s.ee_orientation[3]});
    c.gripper.push_back(0.0);
  }
  return c;
}

}  // namespace

TEST_CASE("auth collect: gap-collect --live records as a keyed allowed sender and keyless or disallowed ones are refused", "[auth][processes][collect]") {
  AuthKeyDir keys("auth-collect");
  const std::string url = hw_url(41);
  const std::string launch_file = keys.file("stack.toml");
  std::ofstream(launch_file) << "[launch]\nname = \"auth-collect\"\nlcm_url = \"" << url << "\"\n\n"
                             << auth_table(keys.key)
                             << "\n[[process]]\nname = \"sim\"\ncommand = \"gap-sim\"\nargs = [\"--config\", \"" << kSrc
                             << "config/sim.toml\", \"--set\", \"camera.enabled=false\", \"--set\", "
                                "\"sim.clock=\\\"realtime\\\"\", \"--set\", \"sim.auto_reset=false\"]\n"
                                "ready_channel = \"ARM_STATE\"\n\n[[process]]\nname = \"servo\"\ncommand = \"gap-servo\"\n"
                                "args = [\"--config\", \""
                             << kSrc << "config/servo.toml\", \"--set\", \"servo.watchdog_ms=1000\"]\nafter = [\"sim\"]\n"
                             << "ready_channel = \"SERVO_STATUS\"\n\n[[process]]\nname = \"expert\"\ncommand = \"gap-expert\"\n"
                                "args = [\"--config\", \""
                             << kSrc << "config/expert.toml\"]\nafter = [\"servo\"]\n";
  auto launch = spawn_env({kBin + "gap-launch", launch_file, "--no-health"}, keys.file("launch.log"), child_env());

  gap::LcmNode node(url, nullptr);  // an observer: status channels are not protected
  gap::LatestSubscription<gap::servo_status_t> servo(node, gap::channels::kServoStatus);
  gap::QueuedSubscription<gap::sim_task_t> tasks(node, gap::channels::kSimTask, 1000);
  AuthStatusBook book(node);
  std::set<int64_t> seeds_seen;
  auto pump = [&] {
    node.handle_for(10);
    gap::sim_task_t t;
    while (tasks.pop_into(&t)) seeds_seen.insert(t.seed);
  };
  const int64_t up_deadline = gap::monotonic_us() + 90000000;
  while (gap::monotonic_us() < up_deadline && !(servo.latest() != nullptr && book.heard("sim") && book.heard("expert")))
    pump();
  INFO("gap-launch:\n" << hw_read(keys.file("launch.log")));
  REQUIRE(servo.latest() != nullptr);
  REQUIRE(book.heard("sim"));

  // The keyed collector.
  const fs::path out = keys.dir / "collect";
  const int64_t t0 = gap::monotonic_us();
  const ToolRun ok = run_pumping({kBin + "gap-collect", "--live", "--task", "pick_place", "--episodes", "1", "--seed", "3",
                                  "--out", out.string(), "--lcm-url", url},
                                 keys.file("collect.log"), auth_env(policy_for(keys.key), "collect"), pump, 120);
  const double collect_s = static_cast<double>(gap::monotonic_us() - t0) * 1e-6;
  INFO("gap-collect:\n" << ok.output);
  REQUIRE(ok.code == 0);
  const auto summary = nlohmann::json::parse(hw_read((out / "summary.json").string()));
  REQUIRE(summary["episodes"].size() == 1);
  const auto& ep = summary["episodes"][0];
  CHECK(ep["success"].get<bool>());
  CHECK(ep["seed"] == 3);
  const fs::path log_file = out / ep["log"].get<std::string>();
  CHECK(fs::exists(log_file));
  CHECK((fs::exists(log_file) ? fs::file_size(log_file) : 0) > 100000);  // the episode's ARM_STATEs at 1 kHz

  // Without the key, and with it as a sender not allowed on SIM_CONTROL: both at once (each
  // waits out gap-collect's 10 s reset timeout).
  const auto before = book.of("sim");
  auto keyless = spawn_env({kBin + "gap-collect", "--live", "--task", "pick_place", "--episodes", "1", "--seed", "901",
                            "--out", (keys.dir / "keyless").string(), "--lcm-url", url, "--logger", ""},
                           keys.file("keyless.log"), child_env());
  auto teleop = spawn_env({kBin + "gap-collect", "--live", "--task", "pick_place", "--episodes", "1", "--seed", "902",
                           "--out", (keys.dir / "teleop").string(), "--lcm-url", url, "--logger", ""},
                          keys.file("teleop.log"), auth_env(policy_for(keys.key), "teleop"));
  int keyless_code = -1, teleop_code = -1;
  const int64_t refuse_deadline = gap::monotonic_us() + 60000000;
  while (gap::monotonic_us() < refuse_deadline && (keyless_code < 0 || teleop_code < 0)) {
    pump();
    if (keyless_code < 0) keyless_code = keyless->poll();
    if (teleop_code < 0) teleop_code = teleop->poll();
  }
  const double refused_s = static_cast<double>(gap::monotonic_us() - t0) * 1e-6 - collect_s;
  INFO("keyless:\n" << hw_read(keys.file("keyless.log")) << "\nteleop:\n" << hw_read(keys.file("teleop.log")));
  CHECK(keyless_code == 1);
  CHECK(teleop_code == 1);
  CHECK_THAT(hw_read(keys.file("keyless.log")), Catch::Contains("did not answer SIM_CONTROL reset"));
  CHECK(seeds_seen.count(901) == 0);
  CHECK(seeds_seen.count(902) == 0);
  const int64_t end = gap::monotonic_us() + 500000;
  while (gap::monotonic_us() < end) pump();
  const auto after = book.of("sim");
  std::printf("auth collect: keyed episode %s in %.1f s (gap-collect %.1f s wall); refused collectors exited %d / %d "
              "after %.1f s\n  %s\n  %s\n",
              ep["success"].get<bool>() ? "success" : "FAILED", ep["duration_s"].get<double>(), collect_s, keyless_code,
              teleop_code, refused_s, auth_line(after).c_str(), auth_line(book.of("servo")).c_str());
  CHECK(book.of("servo").messages_verified >= 30);  // the expert's chunks of the episode
  CHECK(after.rejected_unsigned - before.rejected_unsigned >= 1);
  CHECK(after.rejected_sender - before.rejected_sender >= 1);
  CHECK(after.messages_verified > before.messages_verified);
  CHECK(launch->stop(SIGINT, 30) == 0);
}

TEST_CASE("auth eval: gap-eval --live under a narrowed policy evaluates the expert undisturbed by keyless and disallowed senders", "[auth][processes][eval]") {
  AuthKeyDir keys("auth-eval");
  const std::string url = hw_url(43);
  const fs::path out = keys.dir / "eval";

  gap::LcmNode attacker(url, nullptr);
  auto parsed = gap::auth::Policy::parse(policy_for(keys.key));
  parsed.status_us = 0;
  auto ctx = std::make_shared<gap::auth::Context>(parsed, std::make_shared<gap::auth::KeyRing>(keys.key, parsed.grace_us),
                                                  "teleop");
  gap::LcmNode wrong_sender(url, ctx);
  gap::LatestSubscription<gap::arm_state_t> state(attacker, gap::channels::kArmState);
  AuthStatusBook book(attacker);
  gap::Publisher<gap::action_chunk_t> bad_chunks(attacker, gap::channels::kPolicyAction, 16384);
  gap::Publisher<gap::sim_control_t> bad_control(attacker, gap::channels::kSimControl);
  gap::Publisher<gap::action_chunk_t> teleop_chunks(wrong_sender, gap::channels::kPolicyAction, 16384);
  REQUIRE(teleop_chunks.signs());
  int64_t next = 0, attacks = 0;
  auto pump = [&] {
    attacker.handle_for(10);
    wrong_sender.handle_pending();
    if (state.latest() == nullptr || gap::monotonic_us() < next) return;
    next = gap::monotonic_us() + 100000;
    auto c = hostile_chunk(*state.latest());
    bad_chunks.publish(&c);
    teleop_chunks.publish(&c);
    gap::sim_control_t r{};
    r.command = gap::sim_control_t::COMMAND_RESET;
    r.task = "pick_place";
    r.seed = 777;
    r.placement = "id";
    bad_control.publish(&r);
    ++attacks;
  };
  const ToolRun eval = run_pumping({kBin + "gap-eval", "--live", "--policy", "expert", "--task", "pick_place",
                                    "--episodes", "1", "--seed-base", "5", "--out", out.string(), "--config-dir",
                                    kSrc + "config", "--lcm-url", url, "--ready-timeout", "120", "--set",
                                    "camera.enabled=false", "--set", "servo.watchdog_ms=1000"},
                                   keys.file("eval.log"), auth_env(policy_for(keys.key), "eval"), pump, 200);
  const std::string launch_log = hw_read((out / "live" / "expert.launch.log").string());
  INFO("gap-eval:\n" << eval.output << "\ngap-launch:\n" << launch_log);
  REQUIRE(eval.code == 0);
  const std::string launch_file = hw_read((out / "live" / "expert.launch.toml").string());
  CHECK_THAT(launch_file, Catch::Contains("[auth]") && Catch::Contains(keys.key));
  CHECK_THAT(launch_log, Catch::Contains("auth: on as 'servo'") && Catch::Contains("auth: on as 'expert'"));
  const auto j = nlohmann::json::parse(hw_read((out / "results.json").string()));
  REQUIRE(j["rollouts"].size() == 1);
  const auto& r = j["rollouts"][0];
  CHECK(r["success"].get<bool>());
  CHECK(r["placement_seed"] == 5);
  const auto sim = book.of("sim"), servo = book.of("servo");
  std::printf("auth eval: expert %s in %.1f s while %lld rounds of keyless chunks + resets and 'teleop' chunks\n  %s\n  %s\n",
              r["success"].get<bool>() ? "success" : "FAILED", r["duration_s"].get<double>(),
              static_cast<long long>(attacks), auth_line(sim).c_str(), auth_line(servo).c_str());
  CHECK(attacks >= 20);
  CHECK(servo.rejected_unsigned >= 10);  // keyless chunks
  CHECK(servo.rejected_sender >= 10);    // 'teleop' chunks
  CHECK(servo.messages_verified >= 10);  // the expert's
  CHECK(sim.rejected_unsigned >= 10);    // keyless resets
  CHECK(sim.messages_verified > 1000);   // the servo's commands
}

TEST_CASE("auth eval: gap-eval --live under a narrowed policy lets gap-infer's chunks through as infer", "[auth][processes][eval]") {
  ::setenv("OMP_WAIT_POLICY", "PASSIVE", 1);  // torch here and in gap-infer: no spinning on 2 cores
  AuthKeyDir keys("auth-infer");
  const std::string url = hw_url(45);
  gap::inference::SyntheticCheckpointOptions so;
  so.image_size = 32;
  const std::string ckpt = gap::inference::make_synthetic_checkpoint(keys.file("ckpt"), so);
  gap::LcmNode node(url, nullptr);
  AuthStatusBook book(node);
  const fs::path out = keys.dir / "eval";
  const ToolRun eval = run_pumping({kBin + "gap-eval", "--live", "--policy", ckpt, "--episodes", "1", "--time-limit", "4",
                                    "--out", out.string(), "--config-dir", kSrc + "config", "--lcm-url", url,
                                    "--ready-timeout", "120", "--set", "infer.threads=1"},
                                   keys.file("eval.log"), auth_env(policy_for(keys.key), "eval"), [&] { node.handle_for(10); },
                                   200);
  const std::string launch_log = hw_read((out / "live" / "cpu-small.launch.log").string());
  INFO("gap-eval:\n" << eval.output << "\ngap-launch:\n" << launch_log);
  REQUIRE(eval.code == 0);
  CHECK_THAT(launch_log, Catch::Contains("auth: on as 'infer'"));
  const auto j = nlohmann::json::parse(hw_read((out / "results.json").string()));
  REQUIRE(j["rollouts"].size() == 1);
  CHECK(j["rollouts"][0]["steps"].get<int64_t>() > 0);
  const auto servo = book.of("servo"), infer = book.of("infer");
  std::printf("auth eval (gap-infer): %lld steps in %.1f s\n  %s\n  %s\n",
              static_cast<long long>(j["rollouts"][0]["steps"].get<int64_t>()),
              j["rollouts"][0]["duration_s"].get<double>(), auth_line(infer).c_str(), auth_line(servo).c_str());
  CHECK(infer.messages_signed >= 5);     // its chunks ...
  CHECK(servo.messages_verified >= 5);   // ... verified by the servo
  CHECK(servo.rejected == 0);            // and none refused: "infer" may send POLICY_ACTION
}
