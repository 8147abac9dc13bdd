// The leader arm on the Dynamixel bus emulator (gap-emu-dynamixel's, on a pty): torque off,
// joint angles mapped to the follower (direction, zero offset, gripper range), KIND_JOINT
// chunks only once the follower is in sync, and a chain that stops answering stops them.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include "dynamixel_bus_emulator.hpp"
#include "gap/teleop/keyboard_device.hpp"
#include "gap/teleop/teleop_node.hpp"
#include "gap/teleop_leader/leader_arm_device.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop;
using namespace gap::teleop::testing;
namespace emu = gap::drivers::emu;

namespace {

struct Bus {
  emu::DynamixelBusEmulator emulator{{{1, 0.0}, {2, 0.3}, {3, 0.0}, {4, 0.0}, {5, 0.0}, {6, 0.0}, {7, 0.25}}};
  std::string path = emulator.open_pty();
  std::thread thread{[this] { emulator.serve(); }};
  ~Bus() {
    emulator.stop();
    thread.join();
  }
};

LeaderArmConfig leader_config(const std::string& port) {
  LeaderArmConfig c;
  c.port = port;
  c.ids = {1, 2, 3, 4, 5, 6};
  c.gripper_id = 7;
  c.direction = {1, -1, 1, 1, 1, 1};
  c.zero_offset = {0.0, 0.1, 0.0, 0.0, 0.0, 0.0};
  c.gripper_closed_rad = -0.5;
  c.gripper_open_rad = 0.5;
  return c;
}

bool poll_until(gap::teleop_leader::LeaderArmDevice& dev, OperatorCommand* cmd, int64_t* now, uint64_t accepted) {
  for (int i = 0; i < 500 && dev.counters().accepted < accepted; ++i) {
    *now += 10'000;
    dev.poll(*now, cmd);
  }
  return dev.counters().accepted >= accepted;
}

}  // namespace

TEST_CASE("the leader arm is read with torque off and mapped to the follower's joints") {
  Bus bus;
  gap::teleop_leader::LeaderArmDevice dev(leader_config(bus.path));
  CHECK(!bus.emulator.view(1).torque);
  OperatorCommand cmd;
  int64_t now = 0;
  REQUIRE(poll_until(dev, &cmd, &now, 1));
  REQUIRE(cmd.num_joints == 6);
  const double tick = 2 * M_PI / 4096;
  CHECK(cmd.joint_q[0] == Approx(0.0).margin(tick));
  CHECK(cmd.joint_q[1] == Approx(-(0.3 - 0.1)).margin(tick));  // direction -1, zero offset 0.1
  CHECK(cmd.gripper_opening == Approx(0.75).margin(0.01));    // 0.25 rad in [-0.5, 0.5]
  CHECK(cmd.last_event_us == now);
  CHECK(cmd.deadman);
  bus.emulator.set_position(3, -0.4);
  REQUIRE(poll_until(dev, &cmd, &now, dev.counters().accepted + 2));
  CHECK(cmd.joint_q[2] == Approx(-0.4).margin(tick));
}

TEST_CASE("leader arm teleop: KIND_JOINT chunks once in sync, stopped when the chain goes silent") {
  Bus bus;
  bus.emulator.set_position(1, 0.5);  // far from the follower's 0
  gap::teleop_leader::LeaderArmDevice dev(leader_config(bus.path));
  TeleopConfig config;
  config.input = "leader";
  config.exit_at_end = false;
  gap::LcmNode node("memq://");
  gap::ManualClock clock(1'000'000);
  FakeArm arm(node);
  arm.set_q(1, -0.2);  // the follower where the leader's joint 2 maps to
  Recorder rec(node);
  TeleopNode teleop(node, config, dev, &clock);
  const auto run = [&](double seconds) {
    for (int i = 0; i < static_cast<int>(seconds * 1000); ++i) {
      arm.publish(clock.now_us());
      node.handle_pending();
      teleop.step();
      node.handle_pending();
      rec.drain(clock.now_us());
      clock.advance_us(1000);
    }
  };
  run(0.5);
  CHECK(rec.chunk_list.empty());
  CHECK(teleop.counters().out_of_sync > 0);
  bus.emulator.set_position(1, 0.05);  // the operator brings the leader to the follower's pose
  run(0.5);
  REQUIRE(rec.chunk_list.size() >= 3);
  for (const auto& c : rec.chunk_list) {
    CHECK(c.kind == +gap::action_chunk_t::KIND_JOINT);
    REQUIRE(c.num_joints == 6);
    CHECK(c.joint_q[0][0] == Approx(0.05).margin(0.002));
    CHECK(c.joint_q[8][1] == Approx(-0.2).margin(0.002));
    CHECK(c.gripper[0] == Approx(0.75).margin(0.01));
  }
  CHECK(teleop.engaged());
  bus.emulator.drop_replies(4, 1'000'000);  // a servo stops answering: no complete reading
  const size_t before = rec.chunk_list.size();
  run(1.5);
  CHECK(!teleop.engaged());
  CHECK(teleop.counters().deadman_timeouts == 1);
  CHECK(rec.chunk_list.size() <= before + 8);  // 0.6 s of timeout at 10 Hz, + the stop chunk
  CHECK(rec.chunk_list.back().kind == +gap::action_chunk_t::KIND_JOINT);
  CHECK(dev.counters().ignored > 0);
}

TEST_CASE("MarksFrom: motion from the leader, episode marks from a keyboard") {
  Bus bus;
  gap::teleop_leader::LeaderArmDevice leader(leader_config(bus.path));
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  REQUIRE(master >= 0);
  REQUIRE(::grantpt(master) == 0);
  REQUIRE(::unlockpt(master) == 0);
  KeyboardConfig kc;
  kc.device = ::ptsname(master);
  KeyboardDevice keyboard(kc);
  MarksFrom both(leader, keyboard);
  OperatorCommand cmd;
  REQUIRE(::write(master, "bwy", 3) == 3);  // begin, a motion key (not taken), success
  int64_t now = 0;
  // Until both have spoken: the keys are there at once, the leader's first complete reading
  // takes a few bus round trips (longer on a loaded machine).
  for (int i = 0; i < 2500 && (cmd.num_episode_requests < 2 || cmd.num_joints != 6); ++i) {
    now += 10'000;
    both.poll(now, &cmd);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  REQUIRE(cmd.num_episode_requests == 2);
  CHECK(cmd.episode_requests[0] == EpisodeRequest::kStart);
  CHECK(cmd.episode_requests[1] == EpisodeRequest::kStopSuccess);
  CHECK(cmd.linear.norm() == 0.0);  // the keyboard's motion keys do not drive
  CHECK(cmd.num_joints == 6);       // the leader's reading
  CHECK(std::string(both.kind()) == "leader");
  ::close(master);
}
