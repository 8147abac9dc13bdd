// The real binaries as separate processes over udpm: gap-sim (lockstep, no cameras) +
// gap-servo + gap-teleop fed by a scripted gamepad file on ARM_STATE time. gap-teleop exits
// at the end of the script; the arm moved as commanded and holds; EPISODE came out.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>

#include <csignal>
#include <fstream>
#include <map>
#include <string>

#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop::testing;

namespace {
const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";
const std::string kSrc = std::string(GAP_SOURCE_DIR) + "/";

std::unique_ptr<gap::ChildProcess> spawn(std::vector<std::string> argv, const std::string& log) {
  gap::ChildSpec spec;
  spec.argv = std::move(argv);
  spec.output = log;
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  return std::make_unique<gap::ChildProcess>(spec);
}
}  // namespace

TEST_CASE("processes: gap-sim + gap-servo + gap-teleop from a scripted input file over udpm", "[processes]") {
  // A large receive buffer: gap-sim runs lockstep at full speed, ARM_STATE at several kHz, and
  // a dropped datagram (EPISODE among them) would fail the test, not the stack.
  const std::string url =
      "udpm://239.255.76.67:" + std::to_string(8100 + ::getpid() % 150) + "?ttl=0&recv_buf_size=8388608";
  // A text script (mode auto: *.txt), as a launch file would give gap-teleop.
  const std::string script = scratch_path("processes") + ".txt";
  {
    std::ofstream f(script);
    f << "# time_s code value\n"
         "0.20 BTN_START 1\n0.25 BTN_START 0\n"  // begin an episode
         "0.30 BTN_TL 1\n"                          // deadman
         "0.40 ABS_Y -32767\n1.40 ABS_Y 0\n"       // +x at 0.1 m/s for 1 s
         "2.00 BTN_TL 0\n"                          // release: the arm holds
         "2.50 BTN_NORTH 1\n2.55 BTN_NORTH 0\n"    // success
         "3.00 SYN_REPORT 0\n";                     // the end: gap-teleop exits
  }

  gap::LcmNode node(url);
  std::map<int64_t, Eigen::Vector3d> tool;  // ARM_STATE utime -> tool position
  gap::LatestSubscription<gap::arm_state_t> states(node, gap::channels::kArmState);
  states.on_message([&](const gap::arm_state_t& st) {
    tool[st.utime] = Eigen::Vector3d(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
  });
  Recorder rec(node);

  auto sim = spawn({kBin + "gap-sim", "--config", kSrc + "config/sim.toml", "--set", "camera.enabled=false",
                    "--lcm-url", url},
                   scratch_path("sim.log"));
  auto servo = spawn({kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", url},
                     scratch_path("servo.log"));
  // Wait for the servo to answer (lockstep at full speed) before the operator starts.
  const int64_t ready_deadline = gap::monotonic_us() + 60'000'000;
  size_t seen_states = 0;
  while (gap::monotonic_us() < ready_deadline && seen_states < 500) {
    node.handle_for(10);
    seen_states = tool.size();
  }
  REQUIRE(seen_states >= 500);
  auto teleop = spawn({kBin + "gap-teleop", "--config", kSrc + "config/teleop.toml", "--input", "evdev", "--device",
                       script, "--set", "teleop.clock=\"arm_state\"", "--lcm-url", url},
                      scratch_path("teleop.log"));
  const int64_t deadline = gap::monotonic_us() + 120'000'000;
  int teleop_code = -1;
  while (gap::monotonic_us() < deadline && (teleop_code = teleop->poll()) < 0) {
    node.handle_for(10);
    rec.drain(0);
  }
  const int64_t settle = gap::monotonic_us() + 300'000;
  while (gap::monotonic_us() < settle) node.handle_for(10);
  rec.drain(0);
  CHECK(teleop_code == 0);
  CHECK(servo->stop(SIGTERM, 10.0) == 0);
  CHECK(sim->stop(SIGTERM, 10.0) == 0);

  const auto& chunks = rec.chunk_list;
  REQUIRE(chunks.size() >= 12);
  for (const auto& c : chunks) CHECK(c.source == "teleop");
  CHECK(is_hold(chunks.back()));  // the stop chunk
  REQUIRE(tool.count(chunks.front().obs_utime) == 1);
  REQUIRE(tool.count(chunks.back().obs_utime) == 1);
  const Eigen::Vector3d moved = tool[chunks.back().obs_utime] - tool[chunks.front().obs_utime];
  std::printf("processes: %zu chunks, tool moved %.4f %.4f %.4f m\n", chunks.size(), moved.x(), moved.y(), moved.z());
  CHECK(moved.x() == Approx(0.10).margin(0.025));
  CHECK(std::abs(moved.y()) < 0.01);
  CHECK(std::abs(moved.z()) < 0.01);
  const auto& ev = rec.episode_list;
  REQUIRE(ev.size() == 2);
  CHECK(ev[0].event == +gap::episode_t::EVENT_START);
  CHECK(ev[1].success);
  CHECK(ev[0].task == "pick_place");  // from gap-sim's SIM_TASK
}
