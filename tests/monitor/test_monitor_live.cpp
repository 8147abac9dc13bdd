// The done-when of issue 19 on a live launch/sim.toml stack (its own udpm port, real
// processes under gap-launch): gap-top runs in tmux and is read with capture-pane. Every
// channel's rate on the screen is within 5% of the count in a gap-record log over the same
// 20 s window (the screen says when its window ended; the log stamps each event with its
// receive time); freezing gap-sim (SIGSTOP) turns the servo row BAD within 1 s, and
// gap-launch prints the fault and, after SIGCONT, the recovery; --once --json parses.
#include <catch2/catch.hpp>

#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>
#include <sys/prctl.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <thread>

#include "../tools/child_process.hpp"
#include "gap/monitor/decode.hpp"
#include "run_process.hpp"

namespace fs = std::filesystem;
using gap::tools::testing::ChildProcess;

namespace {

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";

int64_t wall_now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

/// A tmux server of this test's own (-L), so it cannot meet the user's sessions.
class Tmux {
 public:
  Tmux(const std::string& socket, const std::string& command) : socket_(socket) {
    const auto r = gap::testing::run_process("tmux -L " + socket_ + " new-session -d -s top -x 230 -y 60 '" + command + "'");
    started_ = r.code == 0;
    INFO(r.output);
    REQUIRE(started_);
  }
  ~Tmux() {
    if (started_) gap::testing::run_process("tmux -L " + socket_ + " kill-server");
  }
  std::string capture() const { return gap::testing::run_process("tmux -L " + socket_ + " capture-pane -p -t top").output; }

 private:
  std::string socket_;
  bool started_ = false;
};

/// "updated HH:MM:SS.mmm UTC" on the screen -> wall-clock us, on the day nearest to now.
int64_t screen_time_us(const std::string& screen) {
  std::smatch m;
  if (!std::regex_search(screen, m, std::regex(R"(updated (\d\d):(\d\d):(\d\d)\.(\d\d\d) UTC)"))) return 0;
  const int64_t of_day = ((std::stoll(m[1]) * 60 + std::stoll(m[2])) * 60 + std::stoll(m[3])) * 1000000 + std::stoll(m[4]) * 1000;
  const int64_t now = wall_now_us(), day = 86400LL * 1000000;
  int64_t best = 0;
  for (int64_t d = -1; d <= 1; ++d) {
    const int64_t t = (now / day + d) * day + of_day;
    if (best == 0 || std::llabs(t - now) < std::llabs(best - now)) best = t;
  }
  return best;
}

/// channel -> rate from the screen's channel table.
std::map<std::string, double> screen_rates(const std::string& screen) {
  std::map<std::string, double> rates;
  std::istringstream in(screen);
  std::string line;
  bool table = false;
  while (std::getline(in, line)) {
    if (line.rfind("CHANNEL", 0) == 0) {
      table = true;
      continue;
    }
    if (!table) continue;
    if (line.empty()) break;
    std::istringstream row(line);
    std::string channel, type;
    double rate = 0;
    if (row >> channel >> type >> rate) rates[channel] = rate;
  }
  return rates;
}

bool servo_row_is(const std::string& screen, const std::string& health) {
  std::istringstream in(screen);
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("servo ", 0) == 0) {
      std::istringstream row(line);
      std::string name, state, h;
      row >> name >> state >> h;
      return h == health;
    }
  return false;
}

struct Subreaper {
  Subreaper() { prctl(PR_SET_CHILD_SUBREAPER, 1); }
};

}  // namespace

TEST_CASE("gap-top on a live sim stack matches the recorded rates and sees a frozen sim", "[monitor][process][live]") {
  Subreaper subreaper;
  REQUIRE(gap::testing::run_process("tmux -V").code == 0);  // ./run setup installs tmux
  const fs::path dir = fs::temp_directory_path() / ("gap_monitor_live_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string url = gap::tools::testing::unique_udpm_url(41) + "&recv_buf_size=8388608";

  // launch/sim.toml as shipped, on our URL, with paths made absolute (we run from build/).
  std::ifstream in(std::string(GAP_SOURCE_DIR) + "/launch/sim.toml");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  text = std::regex_replace(text, std::regex("\nlcm_url = [^\n]*"), "\nlcm_url = \"" + url + "\"");
  text = std::regex_replace(text, std::regex("\nlog_dir = [^\n]*"), "\nlog_dir = \"" + (dir / "logs").string() + "\"");
  text = std::regex_replace(text, std::regex("\"config/"), "\"" + std::string(GAP_SOURCE_DIR) + "/config/");
  const std::string launch_file = (dir / "sim.toml").string();
  std::ofstream(launch_file) << text;

  ChildProcess launch({kBin + "gap-launch", "--health-interval", "5", launch_file});
  REQUIRE(launch.wait_for("started expert", 120));
  REQUIRE(launch.wait_for("[health] health ", 60));  // the first summary: the stack is up
  std::smatch m;
  const std::string head = launch.output();
  REQUIRE(std::regex_search(head, m, std::regex(R"(started sim \(pid (\d+)\))")));
  const pid_t sim = static_cast<pid_t>(std::stoi(m[1]));

  ChildProcess record({kBin + "gap-record", "--dir", dir.string(), "--name", "live", "--lcm-url", url});
  REQUIRE(record.wait_for("recording", 30));
  Tmux tmux("gap_top_test_" + std::to_string(getpid()),
            kBin + "gap-top --window 20 --no-color --lcm-url \"" + url + "\"");

  // Both have listened for more than the window: read the screen.
  std::this_thread::sleep_for(std::chrono::seconds(23));
  const std::string screen = tmux.capture();
  INFO(screen);
  const int64_t end_us = screen_time_us(screen);
  REQUIRE(end_us > 0);
  const auto rates = screen_rates(screen);
  REQUIRE(rates.count("ARM_STATE") == 1);

  // --once --json while the stack runs.
  ChildProcess once({kBin + "gap-top", "--once", "--json", "--duration", "2", "--lcm-url", url});
  REQUIRE(once.wait_exit(60) != -1);
  const nlohmann::json doc = nlohmann::json::parse(once.output());
  CHECK(doc["heard"] == true);
  bool servo_in_json = false;
  for (const auto& p : doc["processes"]) servo_in_json = servo_in_json || p["name"] == "servo";
  CHECK(servo_in_json);

  // Freeze the sim: the servo row turns BAD within 1 s.
  // Start from a healthy servo (on an overloaded machine it may be timing out now and then).
  bool ok_before = false;
  for (int i = 0; i < 600 && !ok_before; ++i) {
    ok_before = servo_row_is(tmux.capture(), "ok");
    if (!ok_before) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  REQUIRE(ok_before);
  const auto frozen = std::chrono::steady_clock::now();
  const int64_t frozen_wall_us = wall_now_us();
  REQUIRE(kill(sim, SIGSTOP) == 0);
  // Judged by the screen's own "updated" stamp: when gap-top drew the BAD row. The capture
  // (a tmux client per poll) adds its own delay on a loaded machine, reported beside it.
  double seen_after_s = -1, captured_after_s = -1;
  while (std::chrono::steady_clock::now() - frozen < std::chrono::seconds(10)) {
    const std::string now_screen = tmux.capture();
    if (servo_row_is(now_screen, "BAD")) {
      captured_after_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - frozen).count();
      seen_after_s = static_cast<double>(screen_time_us(now_screen) - frozen_wall_us) * 1e-6;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  // ...and stays BAD while the sim is frozen (so it was the freeze, not a passing hiccup).
  std::this_thread::sleep_until(frozen + std::chrono::milliseconds(1500));
  const bool still_bad = servo_row_is(tmux.capture(), "BAD");
  const bool launch_saw_fault = launch.wait_for("[health] servo: BAD", 10);
  REQUIRE(kill(sim, SIGCONT) == 0);
  std::printf("gap-top: servo BAD on a screen drawn %.3f s after SIGSTOP of gap-sim (captured after %.3f s)\n",
              seen_after_s, captured_after_s);
  CHECK(seen_after_s >= 0);
  CHECK(seen_after_s < 1.0);
  CHECK(still_bad);
  CHECK(launch_saw_fault);
  CHECK(launch.wait_for("[health] servo: recovered", 30));
  bool back = false;
  for (int i = 0; i < 300 && !back; ++i) {
    back = servo_row_is(tmux.capture(), "ok");
    if (!back) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  CHECK(back);

  // The log over the same window: every channel with 40+ events in it is on the screen at
  // a rate within 5% of the log's.
  record.signal(SIGINT);
  REQUIRE(record.wait_exit(60) != -1);
  std::string log_path;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".lcmlog") log_path = e.path().string();
  REQUIRE(!log_path.empty());
  lcm::LogFile log(log_path, "r");
  REQUIRE(log.good());
  // Per channel: events in the window, and the span of their seq numbers (what was
  // published in it: lcm-logger itself drops some 1 kHz messages on a loaded machine).
  struct Window {
    int64_t events = 0, first_seq = 0, last_seq = 0;
  };
  std::map<std::string, Window> in_window;
  const int64_t from_us = end_us - 20'000'000;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    if (ev->timestamp <= from_us || ev->timestamp > end_us) continue;
    Window& w = in_window[ev->channel];
    int64_t seq = 0;
    if (gap::monitor::peek_seq(ev->data, ev->datalen, &seq)) {
      if (w.events == 0) w.first_seq = seq;
      w.last_seq = seq;
    }
    ++w.events;
  }
  int compared = 0;
  for (const auto& [channel, w] : in_window) {
    if (w.events < 40) continue;  // events (EPISODE): too few for a rate
    INFO(channel << ": log " << w.events << " events in the window, seq " << w.first_seq << ".." << w.last_seq);
    REQUIRE(rates.count(channel) == 1);
    const double logged = static_cast<double>(w.events) / 20.0;
    const double published = static_cast<double>(w.last_seq - w.first_seq + 1) / 20.0;
    const double shown = rates.at(channel);
    std::printf("%-14s gap-top %8.1f Hz  log %8.1f Hz (%+.2f%%)  log seq span %8.1f Hz (%+.2f%%)\n", channel.c_str(),
                shown, logged, 100.0 * (shown - logged) / logged, published, 100.0 * (shown - published) / published);
    CHECK((std::abs(shown - logged) <= 0.05 * logged || std::abs(shown - published) <= 0.05 * published));
    ++compared;
  }
  CHECK(compared >= 6);  // ARM_STATE, ARM_COMMAND, SERVO_STATUS, SIM_TASK, POLICY_ACTION, EXPERT_PHASE, cameras

  launch.signal(SIGINT);
  CHECK(launch.wait_exit(60) != -1);
  fs::remove_all(dir);
}
