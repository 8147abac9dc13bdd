// The shipped collection launch file, run through gap-launch as a whole stack for each arm:
// the bus emulator + arm driver + gap-camera (two synthetic cameras) + gap-servo + gap-teleop
// on the scripted gamepad session (config/teleop-dry-run.txt). The stack must come up:
// ARM_STATE with no fault, both cameras' images and CAMERA_STATUS, SERVO_STATUS, teleop's
// chunks and its episode marks; and stop cleanly. The file is run as shipped, from the
// repository root as documented, with its defaults (a dry run) except for what would collide
// with another test or a running stack, given as launch arguments: the LCM URL, the
// emulator's socket / pty, the logs.
#include <catch2/catch.hpp>

#include "../tools/child_process.hpp"
#include "hardware_rig.hpp"

namespace fs = std::filesystem;
using namespace gap::testing;

namespace {

void run_collection(const std::string& arm, int salt) {
  const fs::path dir = hw_scratch("collect-" + arm);
  const std::string url = hw_url(salt);
  const std::string emu = "/tmp/gap-test-collect-" + arm + "-" + std::to_string(::getpid());

  StackObserver obs(url);
  // `cd` then exec: the launch file names config/... relative to the repository root.
  gap::tools::testing::ChildProcess launch({"/bin/sh", "-c", "cd \"$0\" && exec \"$@\"", kSrc, kBin + "gap-launch",
                                            "launch/collect.toml", "arm=" + arm, "lcm_url=" + url,
                                            "log_dir=" + (dir / "logs").string(), "emulator=" + emu});
  // The script ends about 8 s after teleop's first ARM_STATE; start-up on a loaded VM can
  // take many seconds more, hence the deadline.
  const bool teleop_done = obs.spin_until([&] { return launch.occurrences("teleop (pid") >= 2 || !launch.running(); }, 120);
  obs.spin(500);
  const std::string out = launch.output();
  INFO(out.substr(out.size() > 6000 ? out.size() - 6000 : 0));
  REQUIRE(teleop_done);
  CHECK_THAT(out, Catch::Contains("teleop (pid") && Catch::Contains("exited with code 0"));
  REQUIRE(launch.running());  // the stack keeps running after the operator's session

  std::printf("collect-%s: %lld ARM_STATE (%lld without fault), %lld wrist / %lld front frames, %lld SERVO_STATUS, "
              "%zu teleop chunks, %zu EPISODE\n",
              arm.c_str(), static_cast<long long>(obs.n_states), static_cast<long long>(obs.n_states_ok),
              static_cast<long long>(obs.n_wrist), static_cast<long long>(obs.n_front),
              static_cast<long long>(obs.n_servo), obs.chunks_from("teleop"), obs.episode_list.size());
  // The arm came up: enabled (no fault flag) for >= 0.4 s at 500 Hz. Not more: the file runs
  // without --realtime, and a driver starved past even the dry run's 500 ms command expiry
  // (this VM under a high load) latches a damping hold; that is the machine, not the stack.
  CHECK(obs.n_states_ok >= 200);
  CHECK(obs.n_wrist >= 60);        // >= 2 s at 30 Hz, each
  CHECK(obs.n_front >= 60);
  CHECK(obs.status_cameras == std::set<std::string>{"wrist", "front"});
  CHECK(obs.n_servo >= 20);
  CHECK(obs.n_servo_tracking >= 1);  // the servo followed teleop's chunks
  CHECK(obs.chunks_from("teleop") >= 20);
  CHECK(obs.chunks_from("teleop") == obs.chunk_list.size());
  // The dry run's marks: two successes and a discard.
  REQUIRE(obs.episode_list.size() == 6);
  int starts = 0, successes = 0, discards = 0;
  for (const auto& e : obs.episode_list) {
    starts += e.event == gap::episode_t::EVENT_START ? 1 : 0;
    successes += e.event == gap::episode_t::EVENT_STOP && e.success ? 1 : 0;
    // EVENT_DISCARD, or the older convention (EVENT_STOP, success false, steps -1).
    discards += e.event == gap::episode_t::EVENT_DISCARD ||
                        (e.event == gap::episode_t::EVENT_STOP && !e.success && e.steps < 0)
                    ? 1
                    : 0;
  }
  CHECK(starts == 3);
  CHECK(successes == 2);
  CHECK(discards == 1);

  launch.signal(SIGINT);
  const int status = launch.wait_exit(60);
  REQUIRE(status != -1);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  CHECK_THAT(launch.output(), Catch::Contains("stack 'collect-" + arm + "' stopped (exit code 0)"));
  CHECK(!hw_path_exists(emu));  // the emulator cleaned up its socket / pty link
}

}  // namespace

TEST_CASE("collect.toml arm=can comes up as a whole stack under gap-launch", "[launch][processes]") { run_collection("can", 1); }

TEST_CASE("collect.toml arm=serial comes up as a whole stack under gap-launch", "[launch][processes]") {
  run_collection("serial", 2);
}
