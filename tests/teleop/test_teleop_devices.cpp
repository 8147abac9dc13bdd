// The input devices on their own: code names, garbage and truncated records counted and
// ignored, live streams over a pty (records split across writes, SYN_DROPPED, the writer
// closing), and the keyboard in a pty (raw mode on, restored, keys, escape sequences).
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <thread>

#include "gap/teleop/evdev_device.hpp"
#include "gap/teleop/keyboard_device.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop;
using namespace gap::teleop::testing;

namespace {

/// A pty pair: the test writes to the master, the device reads the slave.
struct Pty {
  int master = -1;
  std::string slave;
  Pty() {
    master = ::posix_openpt(O_RDWR | O_NOCTTY);
    REQUIRE(master >= 0);
    REQUIRE(::grantpt(master) == 0);
    REQUIRE(::unlockpt(master) == 0);
    slave = ::ptsname(master);
  }
  ~Pty() { close(); }
  void write(const void* data, size_t n) const { REQUIRE(::write(master, data, n) == static_cast<ssize_t>(n)); }
  void write(const std::string& s) const { write(s.data(), s.size()); }
  void close() {
    if (master >= 0) ::close(master);
    master = -1;
  }
};

/// Polls until `done` or 5 s of wall time (a pty hands bytes over asynchronously).
bool poll_until(InputDevice& device, OperatorCommand* cmd, int64_t now_us, const std::function<bool()>& done) {
  for (int i = 0; i < 500; ++i) {
    device.poll(now_us, cmd);
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

EvdevConfig live(const std::string& path) {
  EvdevConfig c;
  c.device = path;
  c.mode = "live";
  return c;
}

}  // namespace

TEST_CASE("evdev code names, numbers, inversion and errors") {
  EventCode c = parse_event_code("-ABS_RY", "k");
  CHECK(c.valid);
  CHECK(c.type == EV_ABS);
  CHECK(c.code == ABS_RY);
  CHECK(c.invert);
  c = parse_event_code("KEY:304", "k");
  CHECK((c.type == EV_KEY && c.code == BTN_SOUTH));
  c = parse_event_code("REL_RZ", "k");
  CHECK((c.type == EV_REL && c.code == REL_RZ && !c.invert));
  CHECK(!parse_event_code("", "k").valid);
  CHECK_THROWS_AS(parse_event_code("ABS_NOPE", "k"), gap::ConfigError);
  CHECK_THROWS_AS(parse_event_code("ABS:99999", "k"), gap::ConfigError);
  CHECK_THROWS_AS(parse_event_code("FOO:1", "k"), gap::ConfigError);
  EvdevConfig bad;
  bad.vx = "BTN_TL";  // a button as an axis
  CHECK_THROWS_AS(bad.validate("x"), gap::ConfigError);
  bad = EvdevConfig{};
  bad.deadman = "ABS_X";
  CHECK_THROWS_AS(bad.validate("x"), gap::ConfigError);
  bad = EvdevConfig{};
  bad.abs_range = {5.0, 5.0};
  CHECK_THROWS_AS(bad.validate("x"), gap::ConfigError);
  CHECK_NOTHROW(EvdevConfig{}.validate("x"));
}

TEST_CASE("garbage records are ignored and counted, a truncated tail is counted") {
  Script s;
  s.add(0.01, 0x1e, 5, 1);             // unknown event type
  s.add(0.02, EV_ABS, ABS_MISC, 77);   // unmapped axis
  s.add(0.03, EV_KEY, BTN_TL, 9);      // impossible key value
  s.add(0.04, EV_REL, REL_MISC, 3);    // unmapped REL
  s.add(0.05, EV_KEY, KEY_F13, 1);     // unmapped key
  s.key(0.06, BTN_TL, 1);              // the one valid record: deadman held
  const std::string path = s.write("garbage");
  {
    std::ofstream f(path, std::ios::binary | std::ios::app);
    f.write("\x01\x02\x03\x04\x05\x06\x07", 7);  // a record cut short
  }
  EvdevConfig c;
  c.device = path;
  EvdevDevice dev(c);
  CHECK(std::string(dev.kind()) == "evdev-replay");
  OperatorCommand cmd;
  dev.poll(1'000'000, &cmd);  // starts the replay: only records at time 0
  dev.poll(2'000'000, &cmd);
  CHECK(dev.finished());
  CHECK(dev.counters().truncated == 1);
  CHECK(dev.counters().ignored == 5);
  CHECK(dev.counters().accepted == 1);
  CHECK(dev.counters().events == s.events.size());
  CHECK(cmd.deadman);
  CHECK(cmd.deadman_is_button);
  CHECK(cmd.last_event_us == 2'000'000);
  CHECK(cmd.linear.norm() == 0.0);
}

TEST_CASE("a replay releases records at the pace of their timestamps") {
  Script s;
  s.abs(0.5, ABS_Y, -32767).abs(1.0, ABS_Y, 0);
  EvdevConfig c;
  c.device = s.write("pace");
  EvdevDevice dev(c);
  OperatorCommand cmd;
  dev.poll(10'000'000, &cmd);
  CHECK(cmd.linear.x() == 0.0);
  dev.poll(10'499'000, &cmd);
  CHECK(cmd.linear.x() == 0.0);
  dev.poll(10'500'000, &cmd);
  CHECK(cmd.linear.x() == Approx(1.0).margin(1e-3));  // inverted ABS_Y, past the dead zone
  CHECK(!dev.finished());
  dev.poll(11'000'000, &cmd);
  CHECK(cmd.linear.x() == 0.0);
  CHECK(dev.finished());
}

TEST_CASE("axes: dead zone, hats, REL full scale and rest after silence") {
  Script s;
  s.abs(0.1, ABS_X, 2000);         // inside the 10% dead zone
  s.abs(0.2, ABS_HAT0X, 1);        // a hat: -1..1 whatever abs_range says
  s.rel(0.3, REL_RZ, 175);         // half of rel_full_scale
  EvdevConfig c;
  c.device = s.write("axes");
  c.wz = "REL_RZ";
  EvdevDevice dev(c);
  OperatorCommand cmd;
  dev.poll(0, &cmd);
  dev.poll(300'000, &cmd);
  CHECK(cmd.linear.y() == 0.0);
  CHECK(cmd.angular.y() == Approx(1.0));
  CHECK(cmd.angular.z() == Approx((0.5 - 0.1) / 0.9));
  dev.poll(350'000, &cmd);
  CHECK(cmd.angular.z() != 0.0);
  dev.poll(450'000, &cmd);  // rel_timeout_s = 0.1 without a REL event: at rest
  CHECK(cmd.angular.z() == 0.0);
}

TEST_CASE("a live stream over a pty: split records, SYN_DROPPED, the writer closing") {
  Pty pty;
  EvdevDevice dev(live(pty.slave));
  CHECK(std::string(dev.kind()) == "evdev");
  OperatorCommand cmd;
  const input_event press = make_input_event(0.0, EV_KEY, BTN_TL, 1);
  const auto* bytes = reinterpret_cast<const uint8_t*>(&press);
  pty.write(bytes, 10);  // half a record: nothing yet
  dev.poll(1000, &cmd);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  dev.poll(2000, &cmd);
  CHECK(dev.counters().events == 0);
  pty.write(bytes + 10, sizeof press - 10);
  REQUIRE(poll_until(dev, &cmd, 3000, [&] { return dev.counters().events == 1; }));
  CHECK(cmd.deadman);
  const input_event dropped = make_input_event(0.0, EV_SYN, SYN_DROPPED, 0);
  pty.write(&dropped, sizeof dropped);
  REQUIRE(poll_until(dev, &cmd, 4000, [&] { return dev.counters().sync_dropped == 1; }));
  CHECK(!cmd.deadman);  // released: the operator presses again
  pty.write(bytes, 5);  // a record cut short by the writer closing
  for (int i = 0; i < 5; ++i) {  // read the 5 bytes into the device's buffer before the hang-up
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    dev.poll(4500, &cmd);
  }
  pty.close();
  REQUIRE(poll_until(dev, &cmd, 5000, [&] { return dev.finished(); }));
  CHECK(dev.counters().truncated == 1);
  CHECK(!cmd.deadman);
}

TEST_CASE("a missing device is an error at start") {
  CHECK_THROWS_AS(EvdevDevice(live("/nonexistent/event99")), std::runtime_error);
  EvdevConfig none;
  CHECK_THROWS_AS(EvdevDevice(none), gap::ConfigError);
}

TEST_CASE("the keyboard in a pty: raw mode, keys, escape sequences, restore, hang-up") {
  Pty pty;
  const int observer = ::open(pty.slave.c_str(), O_RDWR | O_NOCTTY);
  REQUIRE(observer >= 0);
  termios before{};
  REQUIRE(::tcgetattr(observer, &before) == 0);
  REQUIRE((before.c_lflag & ICANON) != 0);
  {
    KeyboardConfig kc;
    kc.device = pty.slave;
    kc.hold_s = 0.5;
    KeyboardDevice kb(kc);
    termios during{};
    REQUIRE(::tcgetattr(observer, &during) == 0);
    CHECK((during.c_lflag & ICANON) == 0);
    CHECK((during.c_lflag & ECHO) == 0);
    CHECK((during.c_lflag & ISIG) != 0);  // Ctrl-C still signals
    OperatorCommand cmd;
    pty.write("w");
    REQUIRE(poll_until(kb, &cmd, 1'000'000, [&] { return kb.counters().events == 1; }));
    CHECK(cmd.linear.x() == 1.0);
    CHECK(cmd.deadman);
    CHECK(!cmd.deadman_is_button);
    CHECK(cmd.last_event_us == 1'000'000);
    kb.poll(1'400'000, &cmd);
    CHECK(cmd.linear.x() == 1.0);  // within hold_s
    kb.poll(1'600'000, &cmd);
    CHECK(cmd.linear.x() == 0.0);  // released (no repeat came)
    pty.write("\x1b[A#v");  // an arrow key (ignored as one), an unknown key, yaw -
    REQUIRE(poll_until(kb, &cmd, 2'000'000, [&] { return kb.counters().events == 6; }));
    CHECK(kb.counters().ignored == 2);
    CHECK(cmd.angular.z() == -1.0);
    CHECK(cmd.linear.norm() == 0.0);
    pty.write("b y uoq");
    REQUIRE(poll_until(kb, &cmd, 2'100'000, [&] { return cmd.quit; }));
    REQUIRE(cmd.num_episode_requests == 3);
    CHECK(cmd.episode_requests[0] == EpisodeRequest::kStart);
    CHECK(cmd.episode_requests[1] == EpisodeRequest::kStopSuccess);
    CHECK(cmd.episode_requests[2] == EpisodeRequest::kDiscard);
    CHECK(cmd.gripper_request == GripperRequest::kOpen);  // the newest: o after the space toggles
  }
  termios after{};
  REQUIRE(::tcgetattr(observer, &after) == 0);
  CHECK(after.c_lflag == before.c_lflag);  // restored
  CHECK(after.c_iflag == before.c_iflag);
  ::close(observer);
}

TEST_CASE("the keyboard refuses a non-terminal") {
  KeyboardConfig kc;
  kc.device = "/dev/null";
  CHECK_THROWS_AS(KeyboardDevice(kc), std::runtime_error);
}

TEST_CASE("the keyboard's terminal hanging up releases the deadman") {
  Pty pty;
  KeyboardConfig kc;
  kc.device = pty.slave;
  KeyboardDevice kb(kc);
  OperatorCommand cmd;
  pty.write("w");
  REQUIRE(poll_until(kb, &cmd, 1000, [&] { return kb.counters().events == 1; }));
  CHECK(cmd.deadman);
  pty.close();  // ssh closed
  REQUIRE(poll_until(kb, &cmd, 2000, [&] { return kb.finished(); }));
  CHECK(!cmd.deadman);
  CHECK(cmd.linear.norm() == 0.0);
}

TEST_CASE("text input scripts: parsed, replayed like recordings, errors name the line") {
  const auto ev = parse_input_script("# a script\n0.3 BTN_TL 1\n\n0.4 ABS_Y -32767  # stick up\n1.0 KEY:304 1\n", "s.txt");
  REQUIRE(ev.size() == 7);  // SYN at 0, then each record with its SYN_REPORT
  CHECK((ev[1].type == EV_KEY && ev[1].code == BTN_TL && ev[1].value == 1));
  CHECK(ev[1].input_event_sec == 0);
  CHECK(ev[1].input_event_usec == 300000);
  CHECK((ev[2].type == EV_SYN && ev[2].code == SYN_REPORT));
  CHECK((ev[3].type == EV_ABS && ev[3].code == ABS_Y && ev[3].value == -32767));
  CHECK((ev[5].type == EV_KEY && ev[5].code == BTN_SOUTH));
  for (const char* bad : {"0.1 ABS_NOPE 1\n", "0.1 BTN_TL\n", "-1 BTN_TL 1\n", "0.1 -ABS_Y 5\n", "x BTN_TL 1\n",
                          "0.1 BTN_TL 1 2\n", "0.1 ABS_Y 99999999999\n"}) {
    INFO(bad);
    CHECK_THROWS_AS(parse_input_script(bad, "s.txt"), gap::ConfigError);
  }
  const std::string path = scratch_path("script") + ".txt";
  {
    std::ofstream f(path);
    f << "0.5 BTN_TL 1\n0.5 ABS_Y -32767\n";
  }
  EvdevConfig c;
  c.device = path;
  EvdevDevice dev(c);
  CHECK(std::string(dev.kind()) == "evdev-replay");
  OperatorCommand cmd;
  dev.poll(0, &cmd);
  CHECK(!cmd.deadman);
  dev.poll(499'000, &cmd);
  CHECK(!cmd.deadman);  // script times are from its start
  dev.poll(500'000, &cmd);
  CHECK(cmd.deadman);
  CHECK(cmd.linear.x() == Approx(1.0).margin(1e-3));
  CHECK(dev.finished());
}
