// Live recordings are training data: the live simulator stack as real processes over udpm
// (gap-sim in real time with cameras, as launch/sim.toml runs it, gap-servo, and either
// gap-teleop from a scripted input file or gap-expert), recorded by gap-record, becomes a
// dataset with gap-train dataset as is. Checked: the episodes kept (a discard dropped, a
// relabel honoured), and every sample's frames paired with its state by the rule gap-infer
// uses (docs/dataset-format.md, "Alignment"), recomputed here from the raw log.
#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/image_t.hpp>
#include <gap/servo_status_t.hpp>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer/messages.hpp"
#include "run_process.hpp"

namespace fs = std::filesystem;

namespace {

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";
const std::string kSrc = std::string(GAP_SOURCE_DIR) + "/";
constexpr int kImage = 128;  // config/sim.toml's camera size: the dataset stores frames as published

fs::path scratch(const std::string& name) {
  const fs::path p = fs::path(GAP_BINARY_DIR) / "tests" / "live_sim_recording" / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

// A port of its own per variant and process (8900-9099: no other test uses them); ttl=0 keeps
// it on this host; the 8 MB buffer keeps camera frames and EPISODE datagrams from being
// dropped under load.
std::string url(int variant) {
  return "udpm://239.255.76.67:" + std::to_string(8900 + (::getpid() % 100) * 2 + variant) +
         "?ttl=0&recv_buf_size=8388608";
}

std::unique_ptr<gap::ChildProcess> spawn(std::vector<std::string> argv, const fs::path& log) {
  gap::ChildSpec spec;
  spec.argv = std::move(argv);
  spec.output = log.string();
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  return std::make_unique<gap::ChildProcess>(spec);
}

// Pumps `node` until `done()` or `seconds` of wall clock (generous: a loaded machine).
bool pump_until(gap::LcmNode& node, const std::function<bool()>& done, double seconds) {
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
  while (!done()) {
    if (gap::monotonic_us() > deadline) return false;
    node.handle_for(10);
  }
  return true;
}

uint64_t dir_bytes(const fs::path& dir) {
  uint64_t n = 0;
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(dir, ec))
    if (f.is_regular_file(ec)) n += f.file_size(ec);
  return n;
}

/// gap-record into `dir`, started and listening: the test pings an unused channel until
/// lcm-logger has written something (it flushes every 100 ms).
std::unique_ptr<gap::ChildProcess> start_recorder(gap::LcmNode& node, const std::string& bus, const fs::path& dir) {
  // What a dataset needs (docs/RECORDING.md): ARM_COMMAND left out halves the message rate,
  // so a logger starved by a loaded machine has less to catch up on.
  auto rec = spawn({kBin + "gap-record", "--dir", (dir / "logs").string(), "--name", "live", "--report-s", "0",
                    "--channels", "ARM_STATE|CAMERA_.*|POLICY_ACTION|EPISODE|SIM_TASK|TEST_RECORDER_.*",
                    "--lcm-url", bus},
                   dir / "record.log");
  gap::Publisher<gap::estop_t> ping(node, "TEST_RECORDER_PING");  // any type; nobody reads it
  gap::estop_t msg{};
  msg.source = "test";
  msg.reason = "is the recorder listening";
  const int64_t deadline = gap::monotonic_us() + 60'000'000;
  while (gap::monotonic_us() < deadline && dir_bytes(dir / "logs") == 0 && rec->poll() < 0) {
    ping.publish(&msg);
    node.handle_for(50);
  }
  REQUIRE(rec->poll() < 0);
  REQUIRE(dir_bytes(dir / "logs") > 0);
  return rec;
}

/// Returns once the recorder has written everything this node received so far: a fence
/// message published now arrives after all of it, and lcm-logger writes in arrival order.
void fence(gap::LcmNode& node, const fs::path& dir) {
  gap::Publisher<gap::estop_t> pub(node, "TEST_RECORDER_FENCE");
  gap::estop_t msg{};
  msg.source = "test";
  const std::string needle = "TEST_RECORDER_FENCE";
  const int64_t deadline = gap::monotonic_us() + 60'000'000;
  for (;;) {
    pub.publish(&msg);
    node.handle_for(100);
    for (const auto& f : fs::directory_iterator(dir / "logs")) {
      std::ifstream in(f.path(), std::ios::binary);
      const auto size = static_cast<std::streamoff>(f.file_size());
      in.seekg(std::max<std::streamoff>(0, size - (4 << 20)));  // the tail: written last
      const std::string tail((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      if (tail.find(needle) != std::string::npos) return;
    }
    REQUIRE(gap::monotonic_us() < deadline);
  }
}

/// The raw log, in the order the recorder received it: states and one camera's frames.
struct LogIndex {
  struct State {
    int64_t utime;
    uint64_t order;
    double p[3];
  };
  struct FrameRec {
    int64_t utime;
    uint64_t order;
    std::vector<uint8_t> rgb;  // packed RGB
  };
  std::vector<State> states;
  std::vector<FrameRec> frames;
};

LogIndex index_log(const fs::path& logs, const std::string& camera_channel) {
  LogIndex x;
  uint64_t order = 0;
  for (const auto& file : gap::trainer::expand_log_paths({logs.string()})) {
    gap::trainer::LogReader reader(file);
    gap::trainer::LogEvent ev;
    while (reader.next(&ev)) {
      ++order;
      if (ev.channel == gap::channels::kArmState) {
        gap::arm_state_t s;
        if (!gap::trainer::decode_message(ev.data, ev.size, &s)) continue;
        x.states.push_back({s.utime, order, {s.ee_position[0], s.ee_position[1], s.ee_position[2]}});
      } else if (ev.channel == camera_channel) {
        gap::image_t img;
        REQUIRE(gap::trainer::decode_message(ev.data, ev.size, &img));
        REQUIRE(img.pixel_format == +gap::image_t::FORMAT_RGB8);
        REQUIRE(img.width == kImage);
        REQUIRE(img.height == kImage);
        const size_t row = static_cast<size_t>(kImage) * 3;
        const size_t stride = img.row_stride > 0 ? static_cast<size_t>(img.row_stride) : row;
        LogIndex::FrameRec f{img.utime, order, {}};
        for (size_t r = 0; r < static_cast<size_t>(kImage); ++r)
          f.rgb.insert(f.rgb.end(), img.data.begin() + static_cast<long>(r * stride),
                       img.data.begin() + static_cast<long>(r * stride + row));
        x.frames.push_back(std::move(f));
      }
    }
  }
  return x;
}

/// Every sample of `ds`: its state is the ARM_STATE at obs_utime, and its wrist frame is the
/// newest frame with utime <= obs_utime that the recorder received before that ARM_STATE.
/// Samples whose ARM_STATE the recorder lost (UDP under load; the builder counts them as
/// sample_state_inexact) are counted in *inexact and not checked. Returns the paired frames'
/// ages [us].
std::vector<int64_t> check_pairing(const gap::trainer::Dataset& ds, const LogIndex& log, int* inexact) {
  REQUIRE(ds.cameras().size() == 2);
  REQUIRE(ds.cameras()[0].name == "wrist");
  const size_t img = static_cast<size_t>(kImage) * kImage * 3;
  std::vector<int64_t> ages;
  *inexact = 0;
  for (int64_t i = 0; i < ds.num_samples(); ++i) {
    const int64_t t = ds.utime()[i];
    const auto st = std::find_if(log.states.begin(), log.states.end(), [t](const auto& s) { return s.utime == t; });
    if (st == log.states.end()) {
      ++*inexact;
      continue;
    }
    for (int d = 0; d < 3; ++d) REQUIRE(ds.state()[i * 7 + d] == Approx(st->p[d]).margin(1e-5));
    const LogIndex::FrameRec* best = nullptr;
    for (const auto& f : log.frames)
      if (f.utime <= t && f.order < st->order && (best == nullptr || f.utime > best->utime)) best = &f;
    REQUIRE(best != nullptr);
    REQUIRE(std::memcmp(ds.images(0) + static_cast<size_t>(i) * img, best->rgb.data(), img) == 0);
    ages.push_back(t - best->utime);
  }
  return ages;
}

/// The EPISODE events the recorder wrote.
std::vector<gap::episode_t> logged_episodes(const fs::path& logs) {
  std::vector<gap::episode_t> v;
  for (const auto& file : gap::trainer::expand_log_paths({logs.string()})) {
    gap::trainer::LogReader reader(file);
    gap::trainer::LogEvent ev;
    while (reader.next(&ev)) {
      gap::episode_t e;
      if (ev.channel == gap::channels::kEpisode && gap::trainer::decode_message(ev.data, ev.size, &e)) v.push_back(e);
    }
  }
  return v;
}

/// Whether the recorder wrote every EPISODE event the test received. lcm-logger (LCM's default
/// queue of 30 messages, ~30 ms of ARM_STATE) lost some on a loaded machine; gap-record's own
/// writer queues 262144 messages, so a lost marker is now a failure (a lost episode in a
/// user's data), not a reason to skip the episode counts.
bool recorder_lost_none(const std::vector<int>& published, const fs::path& logs) {
  std::vector<int> logged;
  for (const auto& e : logged_episodes(logs)) logged.push_back(e.event);
  // Events after the test stopped listening may follow in the log.
  if (logged.size() >= published.size() && std::equal(published.begin(), published.end(), logged.begin())) return true;
  FAIL_CHECK("the recorder lost " << published.size() - std::min(published.size(), logged.size())
                                  << " EPISODE event(s)");
  return false;
}

struct DatasetRun {
  int code = -1;
  nlohmann::json report;
  std::string output;
};

DatasetRun build(const fs::path& dir, const std::string& extra = "") {
  const auto r = gap::testing::run_process(kBin + "gap-train dataset --no-progress --logs " + (dir / "logs").string() +
                                           " --out " + (dir / "ds").string() + " --width 128 --height 128 " + extra);
  DatasetRun d;
  d.code = r.code;
  d.output = r.output;
  const auto brace = r.output.rfind("\n{");
  if (brace != std::string::npos) d.report = nlohmann::json::parse(r.output.substr(brace + 1), nullptr, false);
  return d;
}

void print_ages(const char* what, const std::vector<int64_t>& ages);

/// The stack is up: the servo answers and both cameras publish (the first frame of a
/// software-rendered camera can take a second or more).
void wait_for_stack(gap::LcmNode& node) {
  gap::LatestSubscription<gap::servo_status_t> servo(node, gap::channels::kServoStatus);
  gap::LatestSubscription<gap::image_t> wrist(node, gap::channels::kCameraWrist);
  gap::LatestSubscription<gap::image_t> front(node, gap::channels::kCameraFront);
  REQUIRE(pump_until(
      node, [&] { return servo.latest() != nullptr && wrist.latest() != nullptr && front.latest() != nullptr; }, 90.0));
}

/// Pairing checked on every sample the log has the state of; lost states stay a few.
void check_dataset_pairing(const gap::trainer::Dataset& ds, const fs::path& logs, const nlohmann::json& report,
                           const char* what) {
  int inexact = 0;
  const auto ages = check_pairing(ds, index_log(logs, gap::channels::kCameraWrist), &inexact);
  CHECK(report["dropped"].value("sample_state_inexact", 0) == inexact);
  CHECK(inexact * 10 <= ds.num_samples());
  print_ages(what, ages);  // how old the paired frames were: timing, not checked
  for (const auto a : ages) CHECK(a >= 0);
}

void print_ages(const char* what, const std::vector<int64_t>& ages) {
  if (ages.empty()) return;
  int64_t max = 0, sum = 0;
  for (auto a : ages) {
    max = std::max(max, a);
    sum += a;
  }
  std::printf("%s: %zu samples, paired wrist frame age mean %.1f ms, max %.1f ms\n", what, ages.size(),
              static_cast<double>(sum) / static_cast<double>(ages.size()) / 1e3, static_cast<double>(max) / 1e3);
}

}  // namespace

TEST_CASE("live sim + gap-teleop script recorded by gap-record becomes a dataset: a discard dropped and a relabel kept",
          "[integration]") {
  const fs::path dir = scratch("teleop");
  const std::string bus = url(0);
  // Three episodes in the arm's time: a success, a discard, a failure relabelled a success.
  const fs::path script = dir / "session.txt";
  {
    std::ofstream f(script);
    f << "# time_s code value (config/teleop.toml's gamepad mapping)\n"
         "0.30 BTN_START 1\n0.35 BTN_START 0\n"    // begin episode 0
         "0.40 BTN_TL 1\n0.50 ABS_Y -32767\n1.50 ABS_Y 0\n1.60 BTN_TL 0\n"  // +x for 1 s
         "1.80 BTN_NORTH 1\n1.85 BTN_NORTH 0\n"    // success
         "2.00 BTN_START 1\n2.05 BTN_START 0\n"    // episode 1
         "2.10 BTN_TL 1\n2.20 ABS_X -32767\n2.80 ABS_X 0\n2.90 BTN_TL 0\n"  // +y
         "3.00 BTN_SELECT 1\n3.05 BTN_SELECT 0\n"  // discard
         "3.20 BTN_START 1\n3.25 BTN_START 0\n"    // episode 2
         "3.30 BTN_TL 1\n3.40 ABS_Y 32767\n4.20 ABS_Y 0\n4.30 BTN_TL 0\n"  // -x
         "4.50 BTN_WEST 1\n4.55 BTN_WEST 0\n"      // failure ...
         "4.70 BTN_NORTH 1\n4.75 BTN_NORTH 0\n"    // ... relabelled a success after its stop
         "5.00 SYN_REPORT 0\n";                    // the end: gap-teleop exits
  }
  gap::LcmNode node(bus);
  gap::QueuedSubscription<gap::episode_t> episodes(node, gap::channels::kEpisode, 100);
  auto recorder = start_recorder(node, bus, dir);
  // launch/sim.toml's gap-sim (realtime, auto_reset, cameras) with the marking left to gap-teleop.
  auto sim = spawn({kBin + "gap-sim", "--config", kSrc + "config/sim.toml", "--set", "sim.clock=\"realtime\"", "--set",
                    "sim.auto_reset=true", "--set", "sim.episode_events=false", "--lcm-url", bus},
                   dir / "sim.log");
  auto servo = spawn({kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", bus}, dir / "servo.log");
  wait_for_stack(node);
  auto teleop = spawn({kBin + "gap-teleop", "--config", kSrc + "config/teleop.toml", "--input", "evdev", "--device",
                       script.string(), "--set", "teleop.clock=\"arm_state\"", "--lcm-url", bus},
                      dir / "teleop.log");
  int teleop_code = -1;
  CHECK(pump_until(node, [&] { return (teleop_code = teleop->poll()) >= 0; }, 120.0));
  fence(node, dir);  // the last EPISODE event is in the log
  CHECK(teleop_code == 0);
  CHECK(recorder->stop(SIGINT, 10.0) == 0);
  CHECK(servo->stop(SIGTERM, 10.0) == 0);
  CHECK(sim->stop(SIGTERM, 10.0) == 0);

  std::vector<int> events;
  while (!episodes.empty()) {
    events.push_back(episodes.front().event);
    episodes.pop();
  }
  using E = gap::episode_t;
  CHECK(events == std::vector<int>{E::EVENT_START, E::EVENT_STOP, E::EVENT_START, E::EVENT_DISCARD, E::EVENT_START,
                                   E::EVENT_STOP, E::EVENT_RELABEL});  // gap-teleop's only

  DatasetRun run = build(dir);
  INFO(run.output);
  REQUIRE(run.code == 0);
  REQUIRE(run.report.is_object());
  const auto ds = gap::trainer::Dataset::open((dir / "ds").string());
  check_dataset_pairing(ds, dir / "logs", run.report, "teleop");
  if (!recorder_lost_none(events, dir / "logs")) return;
  CHECK(run.report["episodes_seen"] == 3);
  CHECK(run.report["episodes_kept"] == 2);
  CHECK(run.report["episodes_relabelled"] == 1);
  CHECK(run.report["skipped"]["discarded"] == 1);
  REQUIRE(ds.episodes().size() == 2);
  CHECK(ds.episodes()[0].episode == 0);
  CHECK(ds.episodes()[1].episode == 2);
  for (const auto& ep : ds.episodes()) {
    CHECK(ep.success);
    CHECK(ep.task == "pick_place");  // gap-teleop took it from SIM_TASK
    CHECK(ep.length >= 5);           // ~1 s of driving at 10 Hz, less what a starved recorder lost
  }
  // Episode 0 drove +x (0.1 m), episode 2 -x (0.08 m), first to last sample; loose bounds:
  // a host stall of more than 50 ms makes the servo fault and re-sync.
  const auto dx = [&](const gap::trainer::EpisodeInfo& ep) {
    return ds.state()[(ep.start + ep.length - 1) * 7] - ds.state()[ep.start * 7];
  };
  CHECK(dx(ds.episodes()[0]) > 0.02);
  CHECK(dx(ds.episodes()[1]) < -0.02);
}

TEST_CASE("live sim auto_reset marks the expert's episodes and the recording becomes a dataset", "[integration]") {
  const fs::path dir = scratch("expert");
  const std::string bus = url(1);
  gap::LcmNode node(bus);
  gap::QueuedSubscription<gap::episode_t> episodes(node, gap::channels::kEpisode, 100);
  auto recorder = start_recorder(node, bus, dir);
  // launch/sim.toml as it is (auto_reset marks the episodes), a shorter pause between them.
  auto sim = spawn({kBin + "gap-sim", "--config", kSrc + "config/sim.toml", "--set", "sim.clock=\"realtime\"", "--set",
                    "sim.auto_reset=true", "--set", "sim.auto_reset_delay_s=0.5", "--lcm-url", bus},
                   dir / "sim.log");
  auto servo = spawn({kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", bus}, dir / "servo.log");
  auto expert = spawn({kBin + "gap-expert", "--config", kSrc + "config/expert.toml", "--lcm-url", bus}, dir / "expert.log");
  // Episode 0 began with the sim, before its cameras were up: its first samples have no
  // frame yet (counted, dropped), as in any recording started that way.
  std::vector<gap::episode_t> seen;
  int stops = 0;
  CHECK(pump_until(node,
                   [&] {
                     while (!episodes.empty()) {
                       seen.push_back(episodes.front());
                       if (seen.back().event == gap::episode_t::EVENT_STOP) ++stops;
                       episodes.pop();
                     }
                     return stops >= 2;
                   },
                   150.0));
  fence(node, dir);
  CHECK(recorder->stop(SIGINT, 10.0) == 0);  // the third episode, if started, is cut off by the end of the log
  CHECK(expert->stop(SIGTERM, 10.0) == 0);
  CHECK(servo->stop(SIGTERM, 10.0) == 0);
  CHECK(sim->stop(SIGTERM, 10.0) == 0);
  REQUIRE(seen.size() >= 4);
  CHECK(seen[0].event == +gap::episode_t::EVENT_START);
  CHECK(seen[0].seed == 0);
  CHECK(seen[1].event == +gap::episode_t::EVENT_STOP);
  CHECK(seen[2].event == +gap::episode_t::EVENT_START);
  CHECK(seen[2].seed == 1);
  CHECK(seen[3].event == +gap::episode_t::EVENT_STOP);
  const int successes = (seen[1].success ? 1 : 0) + (seen[3].success ? 1 : 0);

  DatasetRun run = build(dir, "--all");
  INFO(run.output);
  REQUIRE(run.code == 0);
  const auto ds = gap::trainer::Dataset::open((dir / "ds").string());
  check_dataset_pairing(ds, dir / "logs", run.report, "expert");
  std::vector<int> published;
  for (const auto& e : seen) published.push_back(e.event);
  if (!recorder_lost_none(published, dir / "logs")) return;
  CHECK(run.report["episodes_kept"] == 2);
  CHECK(run.report["skipped"].value("missing_stop", 0) <= 1);
  REQUIRE(ds.episodes().size() == 2);
  int labelled = 0;
  for (size_t e = 0; e < 2; ++e) {
    CHECK(ds.episodes()[e].seed == static_cast<int64_t>(e));
    CHECK(ds.episodes()[e].task == "pick_place");
    CHECK(ds.episodes()[e].length >= 20);  // seconds of the expert at 10 Hz
    labelled += ds.episodes()[e].success ? 1 : 0;
  }
  CHECK(labelled == successes);  // the label the sim published
  std::printf("expert: %d of 2 episodes successful\n", successes);
}
