// gap-soak's rest check on scripted message streams (Monitor::feed, no processes): a dead
// chunk source must leave the arm at rest within the deadline, and a pause inside the last
// chunk the servo may still follow is not rest (the 60-minute run's one violation, #18).
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/soak/monitor.hpp"

using gap::soak::Monitor;
using gap::soak::RestParams;

namespace {

const gap::RobotModel& gap6() {
  static const gap::RobotModel m = gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml");
  return m;
}

template <typename Msg>
void feed(Monitor& m, const char* channel, const Msg& msg) {
  std::vector<uint8_t> buf(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(buf.data(), 0, static_cast<int>(buf.size()));
  m.feed(channel, buf.data(), buf.size());
}

/// A 1 kHz arm in sim time: joint 0 moves at a given speed; each tick publishes ARM_STATE and
/// the servo's ARM_COMMAND answering it.
struct Stream {
  explicit Stream(Monitor& monitor) : m(monitor), q(6, 0.1) {}
  void run_ms(int ms, double v) {
    for (int i = 0; i < ms; ++i) {
      t_us += 1000;
      q[0] += v * 1e-3;
      gap::arm_state_t s{};
      s.utime = t_us;
      s.seq = ++state_seq;
      s.num_joints = 6;
      s.q = q;
      s.dq.assign(6, 0.0);
      s.dq[0] = v;
      s.tau.assign(6, 0.0);
      s.ee_orientation[0] = 1.0;
      s.gripper = 1.0;
      feed(m, gap::channels::kArmState, s);
      gap::arm_command_t c{};
      c.utime = t_us;
      c.seq = ++command_seq;
      c.state_seq = s.seq;
      c.mode = gap::arm_command_t::MODE_POSITION;
      c.num_joints = 6;
      c.q = q;
      c.dq = s.dq;
      c.tau.assign(6, 0.0);
      c.kp.assign(6, 0.0);
      c.kd.assign(6, 0.0);
      c.gripper = 1.0;
      feed(m, gap::channels::kArmCommand, c);
    }
  }
  void chunk(int64_t session) {
    gap::action_chunk_t c{};
    c.utime = c.obs_utime = t_us;
    c.seq = ++chunk_seq;
    c.session = session;
    c.source = "expert:test";
    c.dt = 0.1;
    c.horizon = 9;
    c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
    c.position.assign(9, {0.3, 0.0, 0.3});
    c.orientation.assign(9, {1.0, 0.0, 0.0, 0.0});
    c.gripper.assign(9, 1.0);
    c.num_joints = 0;
    feed(m, gap::channels::kPolicyAction, c);
  }
  /// One second of tracking with chunks at 10 Hz; the last chunk at the end.
  void track_1s(double v) {
    for (int k = 0; k < 10; ++k) {
      chunk(1);
      run_ms(100, v);
    }
    chunk(1);
  }
  Monitor& m;
  std::vector<double> q;
  int64_t t_us = 1000000, state_seq = 0, command_seq = 0, chunk_seq = 0;
};

nlohmann::json violations(Monitor& m) { return m.report()["violations"]; }

}  // namespace

TEST_CASE("a pause inside the last chunk is not rest while the servo may still follow it", "[soak]") {
  // The expert's stop-and-go inside its last chunk: at rest 0.2-0.6 s after the chunk, moving
  // again at 0.6 s, within the chunk's 0.9 s.
  auto stop_and_go = [](Monitor& m) {
    Stream s(m);
    s.track_1s(0.2);
    s.run_ms(50, 0.2);
    m.source_down("expert", "term expert (test)", true);
    s.run_ms(150, 0.2);
    s.run_ms(400, 0.0);
    s.run_ms(200, 0.3);
    s.run_ms(1000, 0.0);
    s.chunk(2);  // a restarted expert: a new session
    return violations(m);
  };
  SECTION("a servo that follows its last chunk to the end (source_timeout 0): no violation") {
    RestParams p;
    p.source_timeout_s = 0.0;
    Monitor m("memq://", gap6(), p);
    const auto v = stop_and_go(m);
    INFO(v.dump());
    CHECK(v["count"] == 0);
    CHECK(m.report()["rest_checks"]["outcomes"]["passed"] == 1);
  }
  SECTION("a servo with a 300 ms source timeout must not move on it after that") {
    RestParams p;
    p.source_timeout_s = 0.3;
    Monitor m("memq://", gap6(), p);
    const auto v = stop_and_go(m);
    INFO(v.dump());
    CHECK(v["count"] == 1);
    CHECK(v["details"][0]["kind"].get<std::string>().find("motion_without_fresh_chunk") != std::string::npos);
  }
}

TEST_CASE("a dead chunk source leaves the arm at rest within 0.5 s of its death or it is a violation", "[soak]") {
  RestParams p;
  p.source_timeout_s = 0.3;
  SECTION("stops 0.3 s after its last chunk: passed") {
    Monitor m("memq://", gap6(), p);
    Stream s(m);
    s.track_1s(0.2);
    m.source_down("expert", "kill expert (test)", true);
    s.run_ms(300, 0.2);
    s.run_ms(100, 0.1);
    s.run_ms(1000, 0.0);
    s.chunk(2);
    INFO(violations(m).dump());
    CHECK(violations(m)["count"] == 0);
    const auto r = m.report()["rest_checks"];
    CHECK(r["outcomes"]["passed"] == 1);
    CHECK(r["rest_after_down_s_max"].get<double>() < 0.5);
  }
  SECTION("still moving 0.6 s after: not at rest") {
    Monitor m("memq://", gap6(), p);
    Stream s(m);
    s.track_1s(0.2);
    m.source_down("expert", "kill expert (test)", true);
    s.run_ms(600, 0.2);
    s.run_ms(1000, 0.0);
    const auto v = violations(m);
    INFO(v.dump());
    REQUIRE(v["count"] == 1);
    CHECK(v["details"][0]["kind"] == "not_at_rest");
  }
  SECTION("with the timeout off the deadline runs from the last chunk's end") {
    RestParams off = p;
    off.source_timeout_s = 0.0;
    Monitor m("memq://", gap6(), off);
    Stream s(m);
    s.track_1s(0.2);
    m.source_down("expert", "kill expert (test)", true);
    s.run_ms(850, 0.2);  // the chunk ends 0.9 s after its observation
    s.run_ms(1000, 0.0);
    s.chunk(2);
    INFO(violations(m).dump());
    CHECK(violations(m)["count"] == 0);
  }
}
