// gap::monitor without a bus: the rate / age / interval statistics, sequence-gap drops, the
// fingerprint decoder (every lcmtypes/*.lcm type with every field; hostile payloads), and the
// health rules, change lines and JSON of BusMonitor, all on explicit times.
#include <catch2/catch.hpp>

#include <gap/arm_state_t.hpp>
#include <gap/auth_status_t.hpp>
#include <gap/camera_status_t.hpp>
#include <gap/driver_status_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/infer_status_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <gap/servo_status_t.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>

#include "gap/monitor/bus_monitor.hpp"
#include "gap/monitor/channel_stats.hpp"
#include "gap/monitor/decode.hpp"

using namespace gap::monitor;

namespace {

template <class T>
std::vector<uint8_t> encode(const T& m) {
  std::vector<uint8_t> b(static_cast<size_t>(m.getEncodedSize()));
  m.encode(b.data(), 0, static_cast<int>(b.size()));
  return b;
}

gap::arm_state_t arm_state(int64_t seq) {
  gap::arm_state_t s{};
  s.seq = seq;
  s.utime = seq * 1000;
  s.num_joints = 6;
  s.q.assign(6, 0.1);
  s.dq.assign(6, 0.0);
  s.tau.assign(6, 0.0);
  s.ee_orientation[0] = 1;
  return s;
}

gap::servo_status_t servo_status(int8_t state, int32_t faults) {
  gap::servo_status_t s{};
  s.state = state;
  s.fault_flags = faults;
  s.ticks = 1234;
  return s;
}

const ProcessRow* row(const Snapshot& s, const std::string& name) {
  for (const auto& p : s.processes)
    if (p.name == name) return &p;
  return nullptr;
}
const ChannelRow* channel(const Snapshot& s, const std::string& name) {
  for (const auto& c : s.channels)
    if (c.channel == name) return &c;
  return nullptr;
}

}  // namespace

TEST_CASE("rate over a sliding window cut to the listening time", "[monitor]") {
  ChannelStats s(1000);
  const int64_t t0 = 5'000'000;
  // 100 Hz for 3 s, starting when listening started.
  for (int i = 0; i < 300; ++i) s.on_message(t0 + i * 10'000, true, i);
  const int64_t now = t0 + 2'995'000;
  CHECK(s.count() == 300);
  CHECK(s.count_in_window(now, 1.0) == 100);
  CHECK(s.rate_hz(now, 1.0, t0) == Approx(100.0).epsilon(0.02));
  // A window longer than the listening time is cut to it.
  CHECK(s.rate_hz(now, 10.0, t0) == Approx(300.0 / 2.995).epsilon(0.001));
  // A channel that began inside the window: its intervals since the first message.
  CHECK(s.rate_hz(now, 10.0, t0 - 2'000'000) == Approx(299.0 / 2.995).epsilon(0.001));
  CHECK(s.age_s(now) == Approx(0.005));
  const IntervalStats iv = s.intervals(now, 1.0);
  CHECK(iv.intervals == 99);
  CHECK(iv.min_s == Approx(0.01));
  CHECK(iv.max_s == Approx(0.01));
  CHECK(iv.std_s == Approx(0.0).margin(1e-9));
  CHECK(s.drops() == 0);
  // Nothing more: the rate falls to zero once the window has passed, the age grows.
  CHECK(s.rate_hz(now + 2'000'000, 1.0, t0) == 0.0);
  CHECK(s.age_s(now + 2'000'000) == Approx(2.005));
  ChannelStats empty;
  CHECK(empty.age_s(now) < 0);
  CHECK(empty.rate_hz(now, 1.0, t0) == 0.0);
}

TEST_CASE("interval statistics see jitter and a stall", "[monitor]") {
  ChannelStats s;
  int64_t t = 0;
  // Alternating 8 ms / 12 ms intervals, then one 50 ms stall.
  for (int i = 0; i < 101; ++i) {
    s.on_message(t, false, 0);
    t += (i % 2 == 0) ? 8000 : 12000;
  }
  const int64_t last = t - ((100 % 2 == 0) ? 8000 : 12000);
  s.on_message(last + 50'000, false, 0);
  const IntervalStats iv = s.intervals(last + 50'000, 100.0);
  CHECK(iv.intervals == 101);
  CHECK(iv.min_s == Approx(0.008));
  CHECK(iv.max_s == Approx(0.050));
  const double mean = (50 * 0.008 + 50 * 0.012 + 0.050) / 101;
  CHECK(iv.mean_s == Approx(mean));
  CHECK(iv.std_s > 0.002);
  CHECK(iv.std_s < 0.006);
}

TEST_CASE("a full ring cuts the window to the oldest kept arrival", "[monitor]") {
  ChannelStats s(100);
  for (int i = 0; i < 1000; ++i) s.on_message(i * 1000, true, i);  // 1 kHz for 1 s
  CHECK(s.count_in_window(999'000, 10.0) == 100);
  CHECK(s.rate_hz(999'000, 10.0, 0) == Approx(100.0 / 0.099).epsilon(0.001));
}

TEST_CASE("sequence gaps count drops and restarts count resets", "[monitor]") {
  ChannelStats s;
  s.on_message(1, true, 10);
  s.on_message(2, true, 11);
  s.on_message(3, true, 15);  // 12, 13, 14 lost
  CHECK(s.drops() == 3);
  s.on_message(4, true, 0);   // publisher restarted
  CHECK(s.seq_resets() == 1);
  s.on_message(5, true, 1);
  s.on_message(6, true, 1 + ChannelStats::kMaxSeqGap + 5);  // no plausible gap: a second publisher
  CHECK(s.drops() == 3);
  CHECK(s.seq_resets() == 2);
  s.on_decode_failure();
  CHECK(s.decode_failures() == 1);
}

TEST_CASE("every lcmtypes type decodes by fingerprint with every field", "[monitor]") {
  namespace fs = std::filesystem;
  const auto known = known_type_names();
  const std::set<std::string> names(known.begin(), known.end());
  int types = 0;
  for (const auto& e : fs::directory_iterator(std::string(GAP_SOURCE_DIR) + "/lcmtypes")) {
    if (e.path().extension() != ".lcm") continue;
    const std::string type = e.path().stem().string();
    INFO(type);
    ++types;
    CHECK(names.count(type) == 1);
  }
  CHECK(types == static_cast<int>(names.size()));

  // Field names of arm_state_t, as in the .lcm file.
  std::ifstream in(std::string(GAP_SOURCE_DIR) + "/lcmtypes/arm_state_t.lcm");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::regex field(R"(\n\s+(?!const)\w+\s+(\w+)\s*(\[[^;]*)?;)");
  nlohmann::json j;
  const auto bytes = encode(arm_state(42));
  REQUIRE(decode_to_json(bytes.data(), static_cast<int>(bytes.size()), &j) == DecodeStatus::kOk);
  int fields = 0;
  for (auto it = std::sregex_iterator(text.begin(), text.end(), field); it != std::sregex_iterator(); ++it) {
    INFO((*it)[1]);
    CHECK(j.contains((*it)[1].str()));
    ++fields;
  }
  CHECK(fields == static_cast<int>(j.size()));
  CHECK(j["seq"] == 42);
  CHECK(j["q"].size() == 6);
  CHECK(j["ee_orientation"][0] == 1.0);
  CHECK(std::string(type_name_of(bytes.data(), static_cast<int>(bytes.size()))) == "arm_state_t");
  int64_t seq = 0;
  REQUIRE(peek_seq(bytes.data(), static_cast<int>(bytes.size()), &seq));
  CHECK(seq == 42);
  CHECK_THAT(json_to_text(j), Catch::Contains("seq: 42") && Catch::Contains("q: [0.1, 0.1"));
}

TEST_CASE("hostile payloads are a status not a crash", "[monitor]") {
  nlohmann::json j;
  auto bytes = encode(arm_state(1));
  // Truncated at every length: our fingerprint, undecodable.
  for (size_t n = 8; n < bytes.size(); ++n)
    CHECK(decode_to_json(bytes.data(), static_cast<int>(n), &j) == DecodeStatus::kFailed);
  CHECK(decode_to_json(bytes.data(), 7, &j) == DecodeStatus::kUnknownType);
  CHECK(decode_to_json(nullptr, 0, &j) == DecodeStatus::kUnknownType);
  const char foreign[] = "not an lcm message at all";
  CHECK(decode_to_json(foreign, sizeof foreign, &j) == DecodeStatus::kUnknownType);
  CHECK(type_name_of(foreign, sizeof foreign) == nullptr);
  CHECK(fingerprint_hex(foreign, sizeof foreign).size() == 16);
  // A length field that claims more than there is.
  gap::image_t img{};
  img.size = 4;
  img.data.assign(4, 7);
  auto ib = encode(img);
  ib.resize(ib.size() - 2);
  CHECK(decode_to_json(ib.data(), static_cast<int>(ib.size()), &j) == DecodeStatus::kFailed);
  // Images are summarised, not dumped.
  img.data.assign(1000, 1);
  img.size = 1000;
  const auto full = encode(img);
  REQUIRE(decode_to_json(full.data(), static_cast<int>(full.size()), &j) == DecodeStatus::kOk);
  CHECK(j["data"]["bytes"] == 1000);

  BusMonitor m(MonitorOptions{}, 0);
  m.on_message("ARM_STATE", bytes.data(), 20, 1000);
  m.on_message("ARM_STATE", bytes.data(), static_cast<int>(bytes.size()), 2000);
  m.on_message("OTHER", foreign, sizeof foreign, 3000);
  const Snapshot s = m.snapshot(4000);
  REQUIRE(channel(s, "ARM_STATE") != nullptr);
  CHECK(channel(s, "ARM_STATE")->decode_failures == 1);
  CHECK(channel(s, "ARM_STATE")->count == 2);
  CHECK(channel(s, "ARM_STATE")->health == Health::kWarn);
  REQUIRE(channel(s, "OTHER") != nullptr);
  CHECK(channel(s, "OTHER")->type == "?");
  CHECK(channel(s, "OTHER")->unknown_type == 1);
  CHECK(channel(s, "OTHER")->health == Health::kUnknown);
}

TEST_CASE("the servo is unhealthy on a fault or a stale ARM_STATE and recovers", "[monitor]") {
  MonitorOptions o;
  o.window_s = 1.0;
  BusMonitor m(o, 0);
  HealthWatch watch;
  int64_t t = 0, seq = 0;
  auto tick = [&](int64_t until) {
    for (; t < until; t += 1000) {
      const auto b = encode(arm_state(seq++));
      m.on_message("ARM_STATE", b.data(), static_cast<int>(b.size()), t);
      if (t % 100'000 == 0) {
        const auto st = encode(servo_status(gap::servo_status_t::STATE_TRACKING, 0));
        m.on_message("SERVO_STATUS", st.data(), static_cast<int>(st.size()), t);
      }
    }
  };
  tick(2'000'000);
  Snapshot s = m.snapshot(t);
  REQUIRE(row(s, "servo") != nullptr);
  CHECK(row(s, "servo")->health == Health::kOk);
  CHECK(row(s, "servo")->state == "TRACKING");
  CHECK(channel(s, "ARM_STATE")->rate_hz == Approx(1000).epsilon(0.01));
  CHECK(channel(s, "ARM_STATE")->health == Health::kOk);
  // (t - 1 s, t] holds 9 of the 10 Hz messages at this instant (the 10th is due at t).
  CHECK(channel(s, "SERVO_STATUS")->rate_hz == Approx(9.0));
  CHECK(s.overall == Health::kOk);
  CHECK(watch.update(s).empty());  // first seen healthy: nothing to say
  CHECK_THAT(summary_line(s), Catch::Contains("health ok") && Catch::Contains("servo TRACKING") &&
                                  Catch::Contains("ARM_STATE 999"));

  // The sim freezes: 150 ms without ARM_STATE.
  s = m.snapshot(t + 150'000);
  CHECK(row(s, "servo")->health == Health::kBad);
  CHECK_THAT(row(s, "servo")->reason, Catch::Contains("no ARM_STATE for"));
  CHECK(channel(s, "ARM_STATE")->health == Health::kBad);
  auto lines = watch.update(s);
  REQUIRE(lines.size() == 2);  // servo and arm
  CHECK_THAT(lines[0], Catch::StartsWith("servo: BAD") && Catch::Contains("no ARM_STATE"));
  CHECK(watch.update(m.snapshot(t + 160'000)).empty());  // no repeat while it stays so

  // The servo's own watchdog then reports the fault.
  t += 200'000;
  const auto f = encode(servo_status(gap::servo_status_t::STATE_FAULT, gap::servo_status_t::FAULT_STATE_TIMEOUT));
  m.on_message("SERVO_STATUS", f.data(), static_cast<int>(f.size()), t);
  s = m.snapshot(t);
  CHECK(row(s, "servo")->state == "FAULT");
  CHECK(row(s, "servo")->faults == std::vector<std::string>{"STATE_TIMEOUT"});
  lines = watch.update(s);
  REQUIRE(lines.size() == 1);
  CHECK_THAT(lines[0], Catch::StartsWith("servo: BAD (FAULT") && Catch::Contains("STATE_TIMEOUT"));

  // Message by message, the state changes are events (a fault shorter than a snapshot too).
  auto events = m.take_events();
  REQUIRE(events.size() == 1);
  CHECK(events[0] == "servo: TRACKING -> FAULT (STATE_TIMEOUT)");

  // ARM_STATE comes back, the servo tracks again: one recovery line each.
  tick(t + 500'000);
  events = m.take_events();
  REQUIRE(events.size() == 1);
  CHECK_THAT(events[0], Catch::StartsWith("servo: FAULT -> TRACKING (after 0.") );
  CHECK(m.recent_events(5).size() == 2);
  s = m.snapshot(t);
  CHECK(row(s, "servo")->health == Health::kOk);
  lines = watch.update(s);
  CHECK(lines == std::vector<std::string>{"servo: recovered (TRACKING)", "arm: recovered (running)"});
  const nlohmann::json j = nlohmann::json::parse(to_json(s, "memq://").dump());
  CHECK(j["healthy"] == true);
  CHECK(j["processes"][0]["name"] == "servo");
  CHECK(j["channels"].size() == 2);
}

TEST_CASE("a slow contract channel is flagged once the window is full", "[monitor]") {
  MonitorOptions o;
  o.window_s = 2.0;
  BusMonitor m(o, 0);
  gap::servo_status_t st = servo_status(gap::servo_status_t::STATE_HOLDING, 0);
  for (int i = 0; i < 8; ++i) {  // 4 Hz where 10 Hz is expected
    st.seq = i;
    const auto b = encode(st);
    m.on_message("SERVO_STATUS", b.data(), static_cast<int>(b.size()), i * 250'000);
  }
  CHECK(channel(m.snapshot(1'000'000), "SERVO_STATUS")->health == Health::kOk);  // window not full yet
  const Snapshot s = m.snapshot(2'100'000);  // (0.1 s, 2.1 s]: 7 messages
  CHECK(channel(s, "SERVO_STATUS")->health == Health::kBad);
  CHECK_THAT(channel(s, "SERVO_STATUS")->reason, Catch::Contains("< 50% of 10 Hz"));
}

TEST_CASE("episode outcomes are counted and logged once each", "[monitor]") {
  BusMonitor m(MonitorOptions{}, 0);
  HealthWatch watch;
  gap::episode_t e{};
  e.task = "pick_place";
  auto send = [&](int8_t event, bool success, int64_t t) {
    e.event = event;
    e.success = success;
    e.duration_s = 4.25;
    e.seq++;
    const auto b = encode(e);
    m.on_message("EPISODE", b.data(), static_cast<int>(b.size()), t);
  };
  send(gap::episode_t::EVENT_START, false, 1000);
  e.episode = 0;
  send(gap::episode_t::EVENT_STOP, true, 2000);
  auto lines = watch.update(m.snapshot(3000));
  REQUIRE(lines.size() == 1);
  CHECK(lines[0] == "episode #0 pick_place seed 0: success in 4.2 s (1/1 ok so far)");
  CHECK(watch.update(m.snapshot(4000)).empty());
  e.episode = 1;
  send(gap::episode_t::EVENT_START, false, 5000);
  send(gap::episode_t::EVENT_STOP, false, 6000);
  lines = watch.update(m.snapshot(7000));
  REQUIRE(lines.size() == 1);
  CHECK_THAT(lines[0], Catch::StartsWith("episode #1") && Catch::Contains("failure") && Catch::Contains("1/2 ok"));
  const Snapshot s = m.snapshot(7000);
  CHECK(row(s, "episodes")->counters["succeeded"] == 1);
  CHECK(row(s, "episodes")->counters["stopped"] == 2);
}

TEST_CASE("the dashboard text names every row and tells what to check when quiet", "[monitor]") {
  BusMonitor m(MonitorOptions{}, 0);
  RenderOptions ro;
  ro.url = "udpm://239.255.76.67:7667?ttl=0";
  ro.color = false;
  auto lines = render(m.snapshot(5'000'000), ro);
  std::string all;
  for (const auto& l : lines) all += l + "\n";
  CHECK_THAT(all, Catch::Contains("nothing heard") && Catch::Contains("ip route add 239.0.0.0/8 dev lo") &&
                      Catch::Contains("ttl") && Catch::Contains(ro.url));
  const auto b = encode(servo_status(gap::servo_status_t::STATE_FAULT, 0));
  m.on_message("SERVO_STATUS", b.data(), static_cast<int>(b.size()), 5'000'000);
  ro.color = true;
  lines = render(m.snapshot(5'100'000), ro);
  all.clear();
  for (const auto& l : lines) all += l + "\n";
  CHECK_THAT(all, Catch::Contains("SERVO_STATUS") && Catch::Contains("servo") && Catch::Contains("BAD") &&
                      Catch::Contains("\033[1;31m"));
}

TEST_CASE("driver camera infer and estop rows judge their own status", "[monitor]") {
  BusMonitor m(MonitorOptions{}, 0);
  auto send = [&](const char* channel, const auto& msg, int64_t t) {
    const auto b = encode(msg);
    m.on_message(channel, b.data(), static_cast<int>(b.size()), t);
  };
  gap::driver_status_t d{};
  d.driver = "can";
  d.bus = "can0";
  d.state = gap::driver_status_t::STATE_ENABLED;
  send("DRIVER_STATUS", d, 1000);
  gap::camera_status_t c{};
  c.camera = "wrist";
  c.channel = "CAMERA_WRIST";
  c.state = gap::camera_status_t::STATE_STREAMING;
  send("CAMERA_STATUS", c, 1000);
  gap::infer_status_t inf{};
  inf.model_id = "gap-1";
  inf.device = "cpu";
  send("INFER_STATUS", inf, 1000);
  Snapshot s = m.snapshot(2000);
  CHECK(row(s, "driver:can")->health == Health::kOk);
  CHECK(row(s, "camera:wrist")->health == Health::kOk);
  CHECK(row(s, "infer")->health == Health::kOk);
  CHECK(row(s, "infer")->state == "gap-1 on cpu");

  d.state = gap::driver_status_t::STATE_FAULT;
  d.fault_flags = gap::arm_state_t::FAULT_MISSING_REPLY;
  send("DRIVER_STATUS", d, 100'000);
  c.state = gap::camera_status_t::STATE_BACKOFF;
  c.last_error = "VIDIOC_DQBUF: No such device";
  send("CAMERA_STATUS", c, 100'000);
  gap::estop_t e{};
  e.engage = 1;
  e.source = "teleop";
  send("ESTOP", e, 100'000);
  s = m.snapshot(200'000);
  CHECK(row(s, "driver:can")->health == Health::kBad);
  CHECK(row(s, "driver:can")->faults == std::vector<std::string>{"MISSING_REPLY"});
  CHECK(row(s, "camera:wrist")->health == Health::kBad);
  CHECK_THAT(row(s, "camera:wrist")->reason, Catch::Contains("No such device"));
  CHECK(row(s, "estop")->health == Health::kBad);
  CHECK(row(s, "estop")->state == "ENGAGED");
  // INFER_STATUS went quiet for more than 1 s.
  s = m.snapshot(1'500'000);
  CHECK(row(s, "infer")->health == Health::kBad);
  CHECK_THAT(row(s, "infer")->reason, Catch::Contains("no INFER_STATUS"));
  const auto events = m.take_events();
  CHECK(events == std::vector<std::string>{"driver:can: ENABLED -> FAULT (MISSING_REPLY)", "camera:wrist: STREAMING -> BACKOFF"});
  CHECK(s.overall == Health::kBad);
}

TEST_CASE("auth rows per sender are BAD while rejections grow and ok once they stop", "[monitor]") {
  MonitorOptions o;
  o.window_s = 5.0;
  BusMonitor m(o, 0);
  auto send = [&](const gap::auth_status_t& msg, int64_t t) {
    const auto b = encode(msg);
    m.on_message("AUTH_STATUS", b.data(), static_cast<int>(b.size()), t);
  };
  gap::auth_status_t servo{};
  servo.sender = "gap-servo";
  servo.key_id = 1;
  servo.messages_signed = 100;
  servo.messages_verified = 50;
  servo.rejected = 7;  // before we listened: no growth seen, so no alarm
  servo.rejected_replay = 7;
  gap::auth_status_t sim = servo;
  sim.sender = "gap-sim";
  sim.rejected = 0;
  sim.rejected_replay = 0;
  const int64_t s1 = 1'000'000;
  send(servo, 1 * s1);
  send(sim, 1 * s1);
  Snapshot s = m.snapshot(1 * s1 + 1000);
  REQUIRE(row(s, "auth:gap-servo") != nullptr);
  REQUIRE(row(s, "auth:gap-sim") != nullptr);
  CHECK(row(s, "auth:gap-servo")->health == Health::kOk);
  CHECK(row(s, "auth:gap-servo")->state == "key 1");
  CHECK(row(s, "auth:gap-servo")->channel == "AUTH_STATUS");
  CHECK_THAT(row(s, "auth:gap-servo")->summary, Catch::Contains("rejected 7 (replay 7)"));

  // Forged messages arrive: 3 with a bad MAC within the window -> BAD, naming the reason.
  for (int k = 2; k <= 4; ++k) {
    servo.rejected += 1;
    servo.rejected_bad_mac += 1;
    servo.messages_signed += 10;
    send(servo, k * s1);
    send(sim, k * s1);
  }
  s = m.snapshot(4 * s1 + 1000);
  const ProcessRow* r = row(s, "auth:gap-servo");
  CHECK(r->health == Health::kBad);
  CHECK_THAT(r->reason, Catch::Contains("3 rejected in 5 s") && Catch::Contains("bad MAC 3"));
  CHECK(r->counters["rejected"] == 10);
  CHECK(r->counters["rejected_in_window"] == 3);
  CHECK(r->counters["rejected_by"]["bad_mac"] == 3);
  CHECK(r->counters["rejected_by"]["replay"] == 7);
  CHECK(row(s, "auth:gap-sim")->health == Health::kOk);
  CHECK(s.overall == Health::kBad);
  // In --once --json.
  const nlohmann::json j = to_json(s, "memq://");
  bool found = false;
  for (const auto& p : j["processes"])
    if (p["name"] == "auth:gap-servo") {
      found = true;
      CHECK(p["health"] == "BAD");
      CHECK(p["counters"]["rejected_in_window"] == 3);
    }
  CHECK(found);
  // The dashboard shows the row, in red.
  RenderOptions ro;
  ro.url = "memq://";
  bool red = false;
  for (const auto& line : render(s, ro)) red = red || (line.find("auth:gap-servo") != std::string::npos && line.find("\033[1;31m") == 0);
  CHECK(red);

  // The rejections stop; a window later the row is ok again (the totals stay in the summary).
  for (int k = 5; k <= 10; ++k) {
    send(servo, k * s1);
    send(sim, k * s1);
  }
  s = m.snapshot(10 * s1 + 1000);
  CHECK(row(s, "auth:gap-servo")->health == Health::kOk);
  CHECK(row(s, "auth:gap-servo")->counters["rejected_in_window"] == 0);
  CHECK_THAT(row(s, "auth:gap-servo")->summary, Catch::Contains("rejected 10 (bad MAC 3, replay 7)"));

  // A rotation is a state change; a refused reload is a WARN.
  servo.key_id = 2;
  servo.key_reloads = 1;
  send(servo, 11 * s1);
  sim.key_reload_failures = 1;
  send(sim, 11 * s1);
  s = m.snapshot(11 * s1 + 1000);
  CHECK(row(s, "auth:gap-servo")->state == "key 2");
  CHECK(row(s, "auth:gap-sim")->health == Health::kWarn);
  CHECK_THAT(row(s, "auth:gap-sim")->reason, Catch::Contains("key reload refused"));
  const auto events = m.take_events();
  CHECK(std::find(events.begin(), events.end(), "auth:gap-servo: key 1 -> key 2 (after 10.00 s)") != events.end());

  // A restarted process counts from zero: not a growth, not a crash.
  gap::auth_status_t fresh{};
  fresh.sender = "gap-servo";
  fresh.key_id = 2;
  send(fresh, 12 * s1);
  s = m.snapshot(12 * s1 + 1000);
  CHECK(row(s, "auth:gap-servo")->health == Health::kOk);
  // AUTH_STATUS goes quiet: WARN (authentication may be off now, or the process gone).
  s = m.snapshot(30 * s1);
  CHECK(row(s, "auth:gap-servo")->health == Health::kWarn);
  CHECK_THAT(row(s, "auth:gap-servo")->reason, Catch::Contains("no AUTH_STATUS"));
}
