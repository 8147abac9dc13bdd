// The whole hardware-shaped loop as real processes over udpm, once per arm kind: a bus
// emulator + its driver (the clock: ARM_STATE on CLOCK_MONOTONIC) + gap-camera on an image
// folder made here + gap-servo + gap-teleop on a scripted gamepad file (monotonic clock, as
// on a robot) + gap-record. Then:
//   - gap-train dataset turns the recording into a dataset with the two demonstrations kept
//     and the discarded one skipped, every sample on an ARM_STATE of its own, and every frame
//     paired by the rule of docs/dataset-format.md ("Alignment"), checked here against the
//     log independently: each frame is one grey level, so a sample's pixel says which frame
//     it got;
//   - gap-train policy trains on it for a few steps;
//   - gap-infer serves the checkpoint on the same stack: its chunks reach the servo, none is
//     rejected, the servo tracks them, and every ARM_COMMAND of the run stays within the
//     robot's joint position and velocity limits while the arm stays fault-free.
#include <catch2/catch.hpp>

#include <gap/arm_state_t.hpp>
#include <gap/image_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "gap/common/robot_model.hpp"
#include "hardware_rig.hpp"
#include "run_process.hpp"

namespace fs = std::filesystem;
using namespace gap::testing;

namespace {

constexpr int kFrames = 24;               // the image folder: frame i is one grey level
int level_of(int i) { return 20 + 9 * i; }  // 20 .. 227, 9 apart

constexpr int kOut = 64;  // gap-camera's published size
constexpr int kDs = 32;   // the dataset's

// Two demonstrations (success) and one discarded, in the default gamepad mapping
// (config/teleop.toml); about 6 s from teleop's first ARM_STATE.
const char* kScript =
    "# time_s code value\n"
    "0.30 BTN_START 1\n0.35 BTN_START 0\n"  // begin episode 0
    "0.40 BTN_TL 1\n"                          // deadman
    "0.50 ABS_Y -32767\n1.50 ABS_Y 0\n"       // +x
    "1.60 BTN_TL 0\n"                          // release: stop chunk, hold
    "1.80 BTN_NORTH 1\n1.85 BTN_NORTH 0\n"    // success
    "2.20 BTN_START 1\n2.25 BTN_START 0\n"    // begin episode 1
    "2.30 BTN_TL 1\n"
    "2.40 ABS_Y 32767\n3.40 ABS_Y 0\n"        // -x
    "3.50 BTN_TL 0\n"
    "3.70 BTN_NORTH 1\n3.75 BTN_NORTH 0\n"    // success
    "4.10 BTN_START 1\n4.15 BTN_START 0\n"    // begin episode 2
    "4.20 BTN_TL 1\n"
    "4.30 ABS_X -32767\n4.80 ABS_X 0\n"       // -y
    "4.90 BTN_TL 0\n"
    "5.10 BTN_SELECT 1\n5.15 BTN_SELECT 0\n"  // discard
    "5.60 SYN_REPORT 0\n";                     // the end: gap-teleop exits 0

struct Arm {
  std::string name;
  std::vector<std::string> emulator;  // argv, the path appended after `path_flag`
  std::string path_flag;
  std::string driver;
  std::string driver_conf;
  std::string path_key;  // the driver's key for the emulator path, and its prefix
  std::string path_prefix;
};

std::vector<uint8_t> read_bytes(const fs::path& p) {
  const std::string s = hw_read(p.string());
  return {s.begin(), s.end()};
}

/// Joint position and velocity limits hold for every ARM_COMMAND (consecutive ones as the
/// observer received them: a lost datagram only lowers the apparent speed).
struct CommandCheck {
  explicit CommandCheck(const gap::RobotModel& m) : model(m) {}
  void operator()(const gap::arm_command_t& c) {
    ++count;
    if (c.num_joints != model.num_joints()) {
      ++bad_size;
      return;
    }
    for (int j = 0; j < c.num_joints; ++j) {
      const auto& lim = model.joint(j).limits;
      const auto jj = static_cast<size_t>(j);
      if (!std::isfinite(c.q[jj]) || c.q[jj] < lim.lower - 1e-9 || c.q[jj] > lim.upper + 1e-9) ++out_of_range;
      if (std::abs(c.dq[jj]) > lim.velocity * 1.001 + 1e-9) ++too_fast;
      // Beyond servo.max_state_gap_ms (20) of ARM_STATE silence the servo re-syncs from the
      // measured joints by design: speed is judged between commands of consecutive ticks.
      if (have_prev && c.utime > prev.utime && c.utime - prev.utime <= 20'000) {
        const double v = std::abs(c.q[jj] - prev.q[jj]) / (static_cast<double>(c.utime - prev.utime) * 1e-6);
        max_speed_ratio = std::max(max_speed_ratio, v / lim.velocity);
        if (v > lim.velocity * 1.02) fast_joint = true;
      }
    }
    if (c.gripper < 0.0 || c.gripper > 1.0) ++out_of_range;
    fast_steps += fast_joint ? 1 : 0;
    fast_joint = false;
    prev = c;
    have_prev = true;
  }
  const gap::RobotModel& model;
  gap::arm_command_t prev{};
  bool have_prev = false;
  bool fast_joint = false;
  int64_t count = 0, bad_size = 0, out_of_range = 0, too_fast = 0;
  int64_t fast_steps = 0;  ///< commands with a joint faster than its limit since the previous one
  double max_speed_ratio = 0.0;
};

void run_loop(const Arm& arm, int salt) {
  const fs::path dir = hw_scratch("loop-" + arm.name);
  const std::string url = hw_url(100 + salt);
  const std::string emu_path = "/tmp/gap-test-hwloop-" + arm.name + "-" + std::to_string(::getpid());
  auto log = [&](const std::string& name) { return (dir / (name + ".log")).string(); };
  ::setenv("OMP_WAIT_POLICY", "PASSIVE", 1);  // for the torch children: no spinning on 2 cores

  // A camera "recording" here: an image folder, one uniform grey level per frame.
  fs::create_directories(dir / "frames");
  for (int i = 0; i < kFrames; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "f%03d.png", i);
    REQUIRE(cv::imwrite((dir / "frames" / name).string(), cv::Mat(60, 80, CV_8UC3, cv::Scalar::all(level_of(i)))));
  }
  const std::string script = (dir / "session.txt").string();
  std::ofstream(script) << kScript;
  const gap::RobotModel model = gap::RobotModel::load(kSrc + "robots/gap6/robot.toml");
  CommandCheck commands(model);

  StackObserver obs(url);
  obs.on_command = [&](const gap::arm_command_t& c) { commands(c); };

  // The arm's side runs as on a robot PC, with SCHED_FIFO (driver and servo --realtime, the
  // emulator through chrt, the cameras at 40): on this shared 2-core VM a normal process can
  // be starved for a second when the load is high, which would fault the arm (command
  // expiry) and say nothing about the stack. Where SCHED_FIFO is refused they run without it.
  const bool fifo = std::system("chrt -f 1 true > /dev/null 2>&1") == 0;
  std::vector<std::string> emu_argv = arm.emulator;
  emu_argv.insert(emu_argv.begin() + 1, {arm.path_flag, emu_path});
  if (fifo) emu_argv.insert(emu_argv.begin(), {"chrt", "-f", "79"});
  auto emulator = hw_spawn(emu_argv, log("emulator"));
  REQUIRE(hw_wait([&] { return hw_path_exists(emu_path); }, 20));
  // Relaxed bus timing and a command expiry of 5 s: the emulator is a process of its own, and
  // under a high load even SCHED_FIFO processes here saw LCM's loopback datagrams held back
  // for 500 ms (the kernel's softirq work runs at normal priority). This test is about the
  // data path; the expiry itself is test_drivers_*'s.
  auto driver = hw_spawn({kBin + arm.driver, "--config", kSrc + arm.driver_conf, "--lcm-url", url, "--set",
                          arm.path_key + "=\"" + arm.path_prefix + emu_path + "\"", "--set", "safety.ramp_s=0.2",
                          "--set", "bus.reply_timeout_us=20000", "--set", "safety.missing_limit=50",
                          "--set", "safety.command_expiry_ms=5000", "--realtime"},
                         log("driver"));
  auto camera = hw_spawn({kBin + "gap-camera", "--config", kSrc + "config/camera.toml", "--lcm-url", url, "--set",
                          "camera.wrist.source=\"file:" + (dir / "frames").string() + "\"", "--set",
                          "camera.wrist.output.width=" + std::to_string(kOut), "--set",
                          "camera.wrist.output.height=" + std::to_string(kOut), "--realtime"},
                         log("camera"));
  // A watchdog of 1 s instead of 50 ms: fewer re-syncs after a held-back ARM_STATE (allowed
  // for below).
  auto servo = hw_spawn({kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", url, "--set",
                         "servo.watchdog_ms=1000", "--realtime"},
                        log("servo"));
  const bool up = obs.spin_until([&] { return obs.n_states_ok > 200 && obs.n_wrist > 10 && obs.n_servo > 3; }, 60);
  INFO("driver log:\n" << hw_read(log("driver")) << "\nservo log:\n" << hw_read(log("servo")));
  REQUIRE(up);
  const int64_t timeouts_at_start = obs.servo.latest()->state_timeouts;

  // Recording first; the operator starts once gap-record reports the arm's state.
  auto record = hw_spawn({kBin + "gap-record", "--dir", (dir / "rec").string(), "--name", "hw", "--lcm-url", url,
                          "--report-s", "0.5"},
                         log("record"));
  const bool recording = obs.spin_until([&] { return hw_read(log("record")).find("ARM_STATE") != std::string::npos; }, 30);
  INFO("record log:\n" << hw_read(log("record")));
  REQUIRE(recording);
  auto teleop = hw_spawn({kBin + "gap-teleop", "--config", kSrc + "config/teleop.toml", "--input", "evdev", "--device",
                          script, "--lcm-url", url},
                         log("teleop"));
  int teleop_code = -1;
  obs.spin_until([&] { return (teleop_code = teleop->poll()) >= 0; }, 60);
  obs.spin(500);  // the last marks and the hold reach the recording
  INFO("teleop log:\n" << hw_read(log("teleop")));
  REQUIRE(teleop_code == 0);
  CHECK(record->stop(SIGINT, 20) == 0);
  REQUIRE(obs.episode_list.size() == 6);
  const size_t teleop_chunks = obs.chunks_from("teleop");
  CHECK(teleop_chunks >= 20);

  // The recording -> a dataset.
  fs::path recording_file;
  for (const auto& e : fs::directory_iterator(dir / "rec")) recording_file = e.path();
  REQUIRE(!recording_file.empty());
  const auto ds = dir / "dataset";
  const auto built = gap::testing::run_process_split(
      kBin + "gap-train dataset --logs " + recording_file.string() + " --out " + ds.string() +
          " --cameras wrist=CAMERA_WRIST --width " + std::to_string(kDs) + " --height " + std::to_string(kDs) +
          " --source-prefix teleop --no-progress",
      (dir / "dataset").string());
  INFO("gap-train dataset:\n" << built.out << built.err);
  REQUIRE(built.code == 0);
  const auto report = nlohmann::json::parse(built.out);
  CHECK(report["episodes_seen"] == 3);
  CHECK(report["episodes_kept"] == 2);
  CHECK(report["skipped"].value("discarded", 0) == 1);
  CHECK(report["dropped"].value("sample_state_inexact", 0) == 0);  // every chunk is on an ARM_STATE stamp
  const auto manifest = nlohmann::json::parse(hw_read((ds / "manifest.json").string()));
  REQUIRE(manifest["episodes"].size() == 2);
  for (const auto& ep : manifest["episodes"]) {
    CHECK(ep["success"] == true);
    CHECK(ep["length"].get<int>() >= 5);  // ~1.2 s engaged at 10 Hz (fewer if ARM_STATE was held back)
  }
  const auto n = manifest["num_samples"].get<size_t>();
  const auto utimes_raw = read_bytes(ds / "utime.i64");
  const auto images = read_bytes(ds / "camera_wrist.u8");
  REQUIRE(utimes_raw.size() == n * sizeof(int64_t));
  REQUIRE(images.size() == n * kDs * kDs * 3);
  std::vector<int64_t> utimes(n);
  std::memcpy(utimes.data(), utimes_raw.data(), utimes_raw.size());

  // The pairing rule, replayed on the log: the first ARM_STATE with the sample's utime and the
  // newest frame with utime <= it logged before that state.
  struct Paired {
    int level;
    int64_t frame_utime;
  };
  std::map<int64_t, Paired> expected;
  {
    const std::set<int64_t> wanted(utimes.begin(), utimes.end());
    std::deque<std::pair<int64_t, int>> recent;  // frame utime, its grey level
    lcm::LogFile lf(recording_file.string(), "r");
    REQUIRE(lf.good());
    gap::image_t img;
    gap::arm_state_t st;
    while (const lcm::LogEvent* ev = lf.readNextEvent()) {
      if (ev->channel == gap::channels::kCameraWrist && img.decode(ev->data, 0, ev->datalen) >= 0 && !img.data.empty()) {
        recent.emplace_back(img.utime, img.data[0]);
        if (recent.size() > 64) recent.pop_front();
      } else if (ev->channel == gap::channels::kArmState && st.decode(ev->data, 0, ev->datalen) >= 0 &&
                 wanted.count(st.utime) != 0 && expected.count(st.utime) == 0) {
        for (auto it = recent.rbegin(); it != recent.rend(); ++it)
          if (it->first <= st.utime) {
            expected[st.utime] = {it->second, it->first};
            break;
          }
      }
    }
  }
  size_t matched = 0;
  int64_t max_age = 0;
  std::vector<int64_t> ages;
  for (size_t k = 0; k < n; ++k) {
    INFO("sample " << k << " utime " << utimes[k]);
    REQUIRE(expected.count(utimes[k]) == 1);
    const Paired& p = expected[utimes[k]];
    const int got = images[k * kDs * kDs * 3];
    matched += std::abs(got - p.level) <= 2 ? 1 : 0;
    ages.push_back(utimes[k] - p.frame_utime);
    max_age = std::max(max_age, utimes[k] - p.frame_utime);
  }
  std::sort(ages.begin(), ages.end());
  std::printf("%s: %zu samples, frames paired as the rule says: %zu; frame age at the state median %.1f ms, max %.1f ms\n",
              arm.name.c_str(), n, matched, static_cast<double>(ages[ages.size() / 2]) / 1000.0,
              static_cast<double>(max_age) / 1000.0);
  CHECK(matched == n);
  CHECK(ages.front() >= 0);
  // Same clock (CLOCK_MONOTONIC) on both sides: ages of a frame period or so (a starved
  // camera process may add some), not years (a realtime-clock stamp) or negative. The bound
  // is about the clock, not the latency: 1 s.
  CHECK(max_age <= 1'000'000);

  // A few training steps.
  const std::string ckpt = (dir / "policy.ckpt").string();
  const auto trained = gap::testing::run_process_split(
      kBin + "gap-train policy --data " + ds.string() + " --out " + ckpt +
          " --method concat --preset cpu-small --epochs 1 --max-steps-per-epoch 3 --batch 4 --threads 1"
          " --loader-threads 0 --no-progress",
      (dir / "train").string());
  INFO("gap-train policy:\n" << trained.out << trained.err);
  REQUIRE(trained.code == 0);
  REQUIRE(fs::is_regular_file(ckpt));

  // gap-infer on the same stack, in place of the operator.
  const gap::servo_status_t before = *obs.servo.latest();
  const int64_t tracking_before = obs.n_servo_tracking;
  const int64_t states_before = obs.n_states, states_ok_before = obs.n_states_ok;
  obs.flags_seen = 0;
  auto infer = hw_spawn({kBin + "gap-infer", "--checkpoint", ckpt, "--lcm-url", url, "--set", "infer.threads=1", "--set",
                         "infer.warmup_runs=1"},
                        log("infer"));
  const bool served = obs.spin_until([&] {
    return obs.chunks_from("policy:") >= 20 && obs.servo.latest()->chunks_received >= before.chunks_received + 20;
  }, 90);
  INFO("infer log:\n" << hw_read(log("infer")));
  REQUIRE(served);
  const gap::servo_status_t after = *obs.servo.latest();
  std::printf("%s: gap-infer %zu chunks; servo received %lld, rejected %lld, tracking in %lld status messages; "
              "%lld ARM_COMMAND, fastest joint at %.2f of its velocity limit\n",
              arm.name.c_str(), obs.chunks_from("policy:"),
              static_cast<long long>(after.chunks_received - before.chunks_received),
              static_cast<long long>(after.chunks_rejected - before.chunks_rejected),
              static_cast<long long>(obs.n_servo_tracking - tracking_before), static_cast<long long>(commands.count),
              commands.max_speed_ratio);
  // The servo takes gap-infer's chunks: a chunk it could not use for what it is (its format,
  // its frame, NaN, the wrong size, out of the workspace) would be refused every time. Some
  // may be refused for their age when the VM holds datagrams back (older than
  // servo.chunk.max_age_ms against the newest ARM_STATE, or observed before the servo's
  // re-sync after an ARM_STATE gap): 0 on a quiet machine, a few at a load of 20.
  const int64_t received = after.chunks_received - before.chunks_received;
  const int64_t rejected = after.chunks_rejected - before.chunks_rejected;
  CHECK(rejected * 4 <= received);
  CHECK(obs.n_servo_tracking > tracking_before);
  // While it drove, the driver never refused a command (REJECTED), no motor reported an
  // error, no e-stop, and the servo never stopped answering for the 5 s expiry. Not judged:
  // the bus timing bits (a missing reply of a cycle; FAULT_DISABLED after safety.missing_limit
  // of them, which here means the emulator's pty was starved, not the policy), a joint at its
  // limit (a policy trained for three steps goes wherever it likes; the servo stops it there).
  const int32_t serious = gap::arm_state_t::FAULT_COMMAND_REJECTED | gap::arm_state_t::FAULT_COMMAND_TIMEOUT |
                          gap::arm_state_t::FAULT_ESTOP | gap::arm_state_t::FAULT_MOTOR;
  const int64_t driven = obs.n_states - states_before, driven_ok = obs.n_states_ok - states_ok_before;
  std::printf("%s: ARM_STATE fault bits seen while gap-infer drove: 0x%x (%lld of %lld states)\n", arm.name.c_str(),
              obs.flags_seen, static_cast<long long>(driven - driven_ok), static_cast<long long>(driven));
  CHECK((obs.flags_seen & serious) == 0);
  CHECK(infer->stop(SIGTERM, 20) == 0);

  CHECK(commands.count > 1000);
  CHECK(commands.bad_size == 0);
  CHECK(commands.out_of_range == 0);
  CHECK(commands.too_fast == 0);
  obs.spin(300);  // the status after the last command seen
  const int64_t timeouts = obs.servo.latest()->state_timeouts - timeouts_at_start;
  std::printf("%s: %lld servo watchdog expiries, %lld commands faster than a joint's limit (re-syncs)\n",
              arm.name.c_str(), static_cast<long long>(timeouts), static_cast<long long>(commands.fast_steps));
  CHECK(commands.fast_steps <= timeouts);
  CHECK(servo->stop(SIGTERM, 20) == 0);
  CHECK(camera->stop(SIGTERM, 20) == 0);
  CHECK(driver->stop(SIGTERM, 20) == 0);
  CHECK(emulator->stop(SIGTERM, 20) == 0);
}

}  // namespace

TEST_CASE("hardware loop on the CAN arm: teleop recording to dataset to policy to gap-infer", "[integration][processes]") {
  run_loop({"can", {kBin + "gap-emu-can", "--start", "0,0.5,-0.9,0,-0.6,0"}, "--listen", "gap-driver-can",
            "config/driver-can.toml", "bus.transport", "unix:"},
           1);
}

TEST_CASE("hardware loop on the Dynamixel arm: teleop recording to dataset to policy to gap-infer",
          "[integration][processes]") {
  run_loop({"serial", {kBin + "gap-emu-dynamixel", "--start", "0,0.5,-0.9,0,-0.6,0,0"}, "--link", "gap-driver-serial",
            "config/driver-serial.toml", "bus.port", ""},
           2);
}
