// gap-launch: validation, start order with ready channels, restart with backoff and a limit,
// reverse-order shutdown with escalation, no child left after SIGTERM or SIGKILL, and the
// [health] lines (a fault and its recovery, episode outcomes, the periodic summary); the
// shipped robot-PC files (collect / deploy / robot.toml) pass --check for both arms, dry run
// and on the arm, and refuse bad arguments.
#include <catch2/catch.hpp>

#include <gap/episode_t.hpp>
#include <gap/servo_status_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <sys/prctl.h>

#include <filesystem>
#include <algorithm>
#include <fstream>
#include <map>
#include <regex>

#include "child_process.hpp"
#include "gap/tools/launch_spec.hpp"

namespace fs = std::filesystem;
using gap::tools::testing::ChildProcess;

namespace {

const std::string kLaunch = std::string(GAP_BINARY_DIR) + "/bin/gap-launch";
const std::string kPing = std::string(GAP_BINARY_DIR) + "/tests/gap-test-ping";

fs::path temp_dir() {
  static int n = 0;
  const fs::path d = fs::temp_directory_path() / ("gap_launch_test_" + std::to_string(getpid()) + "_" + std::to_string(n++));
  fs::create_directories(d);
  return d;
}

std::string write(const fs::path& dir, const std::string& text) {
  const fs::path p = dir / "stack.toml";
  std::ofstream(p) << text;
  return p.string();
}

/// pids of "started NAME (pid N)" lines, in order.
std::vector<pid_t> started_pids(const std::string& output, const std::string& name) {
  std::vector<pid_t> pids;
  const std::regex re("started " + name + " \\(pid ([0-9]+)\\)");
  for (auto it = std::sregex_iterator(output.begin(), output.end(), re); it != std::sregex_iterator(); ++it)
    pids.push_back(static_cast<pid_t>(std::stoi((*it)[1])));
  return pids;
}

struct Subreaper {
  // Orphans of the launcher come to this test process, so they can be reaped and counted.
  Subreaper() { prctl(PR_SET_CHILD_SUBREAPER, 1); }
};

}  // namespace

TEST_CASE("launch files are validated before anything starts", "[launch]") {
  using gap::tools::parse_launch_text;
  const std::string head = "[launch]\nname = \"t\"\n";
  const auto spec = parse_launch_text(head +
                                          "[[process]]\nname = \"c\"\ncommand = \"sleep\"\nafter = [\"b\"]\n"
                                          "[[process]]\nname = \"a\"\ncommand = \"sleep\"\nrestart = \"always\"\n"
                                          "[[process]]\nname = \"b\"\ncommand = \"sleep\"\nafter = [\"a\"]\nenv = { X = \"1\" }\n",
                                      "t.toml");
  REQUIRE(spec.processes.size() == 3);
  CHECK(spec.processes[0].name == "a");
  CHECK(spec.processes[1].name == "b");
  CHECK(spec.processes[2].name == "c");
  CHECK(spec.processes[0].restart == gap::tools::RestartPolicy::kAlways);
  CHECK(spec.processes[1].env.at("X") == "1");

  auto error = [&](const std::string& text) -> std::string {
    try {
      parse_launch_text(text, "bad.toml");
    } catch (const gap::tools::LaunchError& e) {
      return e.what();
    }
    return "";
  };
  const std::string proc = "[[process]]\nname = \"a\"\ncommand = \"sleep\"\n";
  CHECK_THAT(error(proc), Catch::Contains("[launch]"));
  CHECK_THAT(error(head), Catch::Contains("no [[process]]"));
  CHECK_THAT(error(head + proc + "colour = 1\n"), Catch::Contains("unknown key 'colour'"));
  CHECK_THAT(error(head + proc + proc), Catch::Contains("duplicate"));
  CHECK_THAT(error(head + proc + "restart = \"sometimes\"\n"), Catch::Contains("never | on-failure | always"));
  CHECK_THAT(error(head + proc + "after = [\"zz\"]\n"), Catch::Contains("unknown process 'zz'"));
  CHECK_THAT(error(head + proc + "args = \"x\"\n"), Catch::Contains("args"));
  CHECK_THAT(error(head + proc + "max_restarts = -1\n"), Catch::Contains("max_restarts"));
  CHECK_THAT(error(head + "[[process]]\nname = \"a\"\n"), Catch::Contains("command"));
  CHECK_THAT(error(head + "[[process]]\nname = \"a\"\ncommand = \"x\"\nafter = [\"b\"]\n"
                          "[[process]]\nname = \"b\"\ncommand = \"x\"\nafter = [\"a\"]\n"),
             Catch::Contains("cycle"));
  CHECK_THAT(error(head + "[[process\n"), Catch::Contains("not valid TOML"));
}

TEST_CASE("gap-launch --check validates without starting anything", "[launch][process]") {
  const auto dir = temp_dir();
  ChildProcess good({kLaunch, "--check",
                     write(dir, "[launch]\nname = \"t\"\n[[process]]\nname = \"a\"\ncommand = \"sleep\"\nargs = [\"100\"]\n")});
  REQUIRE(good.wait_exit(30) != -1);
  CHECK_THAT(good.output(), Catch::Contains("start order") && Catch::Contains("sleep"));
  CHECK_THAT(good.output(), !Catch::Contains("started"));

  ChildProcess bad({kLaunch, "--check", write(dir, "[launch]\nname = \"t\"\n[[process]]\nname = \"a\"\n")});
  const int status = bad.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 2);
  CHECK_THAT(bad.output(), Catch::Contains("command"));

  ChildProcess missing({kLaunch, "--check",
                        write(dir, "[launch]\nname = \"t\"\n[[process]]\nname = \"a\"\ncommand = \"no-such-binary-xyz\"\n")});
  const int s2 = missing.wait_exit(30);
  REQUIRE(WIFEXITED(s2));
  CHECK(WEXITSTATUS(s2) == 2);
  CHECK_THAT(missing.output(), Catch::Contains("NOT FOUND"));

  // Every shipped launch file is valid.
  const fs::path launch_dir = std::string(GAP_SOURCE_DIR) + "/launch";
  REQUIRE(fs::is_directory(launch_dir));
  for (const auto& entry : fs::directory_iterator(launch_dir)) {
    if (entry.path().extension() != ".toml") continue;
    INFO(entry.path());
    CHECK_NOTHROW(gap::tools::load_launch_file(entry.path().string()));
  }
}

TEST_CASE("the robot-PC launch files pass --check for both arms as dry runs and on the arm", "[launch][process]") {
  const std::string dir = std::string(GAP_SOURCE_DIR) + "/launch/";
  // What a lab passes on its robot PC (docs/real-arm.md): the bus and its own configs.
  const std::map<std::string, std::vector<std::string>> robot_args = {
      {"can", {"bus=can0", "driver_config=/etc/gap-stack/driver-can.toml"}},
      {"serial", {"bus=/dev/serial/by-id/usb-FTDI_X-if00-port0", "driver_config=/etc/gap-stack/driver-serial.toml"}}};
  const std::map<std::string, std::vector<std::string>> stack_args = {
      {"collect", {"camera_config=/etc/gap-stack/cameras.toml", "teleop_device=/dev/input/by-id/usb-pad-event-joystick"}},
      {"deploy", {"camera_config=/etc/gap-stack/cameras.toml", "checkpoint=/srv/gap/policy.ckpt"}},
      {"robot", {}}};
  auto check = [&](const std::vector<std::string>& words) {
    std::vector<std::string> argv = {kLaunch, "--check"};
    argv.insert(argv.end(), words.begin(), words.end());
    ChildProcess run(argv);
    const int status = run.wait_exit(60);
    REQUIRE(WIFEXITED(status));
    return std::make_pair(WEXITSTATUS(status), run.output());
  };
  for (const std::string stack : {"collect", "deploy", "robot"}) {
    for (const std::string arm : {"can", "serial"}) {
      const std::string emulator = arm == "can" ? "bin/gap-emu-can" : "bin/gap-emu-dynamixel";  // the command
      const std::string driver = arm == "can" ? "gap-driver-can" : "gap-driver-serial";
      {
        const auto [code, out] = check({dir + stack + ".toml", "arm=" + arm});
        INFO(out);
        CHECK(code == 0);
        CHECK_THAT(out, Catch::Contains("launch '" + stack + "-" + arm + "'") && Catch::Contains(emulator) &&
                            Catch::Contains(driver) && Catch::Contains("dry_run=true") &&
                            Catch::Contains("safety.command_expiry_ms=500") && !Catch::Contains("NOT FOUND"));
        if (stack != "robot") CHECK_THAT(out, Catch::Contains("camera.wrist.source=synthetic:bars"));
      }
      std::vector<std::string> words = {dir + stack + ".toml", "arm=" + arm, "dry_run=false", "realtime=true"};
      words.insert(words.end(), robot_args.at(arm).begin(), robot_args.at(arm).end());
      words.insert(words.end(), stack_args.at(stack).begin(), stack_args.at(stack).end());
      const auto [code, out] = check(words);
      INFO(out);
      CHECK(code == 0);
      // On the arm: no emulator, none of the dry run's relaxations, the lab's bus and configs.
      CHECK_THAT(out, Catch::Contains(driver) && !Catch::Contains(emulator) && !Catch::Contains("command_expiry_ms") &&
                          !Catch::Contains("synthetic") && Catch::Contains("--realtime") &&
                          Catch::Contains("driver_config=/etc/gap-stack/driver-" + arm + ".toml"));
      CHECK_THAT(out, Catch::Contains(arm == "can" ? "bus.transport=can:can0" : "bus.port=/dev/serial/by-id/usb-FTDI_X-if00-port0"));
      if (stack == "collect") CHECK_THAT(out, Catch::Contains("--device /dev/input/by-id/usb-pad-event-joystick"));
      if (stack == "deploy") CHECK_THAT(out, Catch::Contains("--checkpoint /srv/gap/policy.ckpt"));
    }
  }
  // A mistake in the arguments: exit 2, one line saying what is wrong and what would be right.
  const std::vector<std::pair<std::vector<std::string>, std::string>> bad = {
      {{dir + "collect.toml", "arm=foo"}, "arm=foo: expected one of can, serial"},
      {{dir + "deploy.toml", "dry_run=no"}, "dry_run=no: expected one of true, false"},
      {{dir + "collect.toml", "can_if=can0"}, "unknown argument 'can_if'"},
      {{dir + "collect.toml", "dry_run=false", "bus=can0", "driver_config=d.toml", "camera_config=c.toml"},
       "argument 'teleop_device' is required when dry_run=false"},
      {{dir + "deploy.toml", "arm=serial", "dry_run=false"}, "argument 'bus' is required when dry_run=false"},
      {{dir + "robot.toml", "arm"}, "expected name=value"}};
  for (const auto& [words, message] : bad) {
    const auto [code, out] = check(words);
    INFO(out);
    CHECK(code == 2);
    CHECK(std::count(out.begin(), out.end(), '\n') == 1);
    CHECK_THAT(out, Catch::StartsWith("gap-launch: ") && Catch::Contains(message));
  }
}

TEST_CASE("start order follows 'after' and ready channels, and SIGTERM stops all", "[launch][process]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  const std::string url = gap::tools::testing::unique_udpm_url(1);
  const std::string file = write(dir, "[launch]\nname = \"order\"\nlcm_url = \"" + url + "\"\nlog_dir = \"" +
                                          (dir / "logs").string() + "\"\nstop_timeout_s = 2\n"
                                          "[[process]]\nname = \"c\"\ncommand = \"sleep\"\nargs = [\"300\"]\nafter = [\"b\"]\n"
                                          "[[process]]\nname = \"b\"\ncommand = \"sh\"\nargs = [\"-c\", \"echo hello from b; exec sleep 300\"]\nafter = [\"a\"]\n"
                                          "[[process]]\nname = \"a\"\ncommand = \"" + kPing + "\"\n"
                                          "args = [\"" + url + "\", \"READY_A\", \"500\", \"100\"]\nready_channel = \"READY_A\"\n");
  ChildProcess launch({kLaunch, file});
  REQUIRE(launch.wait_for("started c", 60));
  REQUIRE(launch.wait_for("[b] hello from b", 30));
  const std::string out = launch.output();
  const auto a = out.find("started a");
  const auto ready = out.find("a ready (heard READY_A)");
  const auto b = out.find("started b");
  const auto c = out.find("started c");
  REQUIRE(a != std::string::npos);
  REQUIRE(ready != std::string::npos);
  CHECK(a < ready);
  CHECK(ready < b);
  CHECK(b < c);
  std::vector<pid_t> pids = {started_pids(out, "a").at(0), started_pids(out, "b").at(0), started_pids(out, "c").at(0)};

  launch.signal(SIGTERM);
  const int status = launch.wait_exit(60);
  REQUIRE(status != -1);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  for (pid_t p : pids) CHECK(gap::tools::testing::wait_gone(p, 10));
  // Reverse order: c is stopped first, a last.
  const std::string end = launch.output();
  CHECK(end.find("stopping c") < end.find("stopping b"));
  CHECK(end.find("stopping b") < end.find("stopping a"));
  // Output was also written to log_dir/<name>.log.
  std::ifstream blog(dir / "logs" / "b.log");
  std::string line;
  std::getline(blog, line);
  CHECK(line == "hello from b");
}

TEST_CASE("a crashing child is restarted with backoff and given up after its limit", "[launch][process]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  const std::string file = write(dir, "[launch]\nname = \"crash\"\nbackoff_initial_s = 0.1\nbackoff_max_s = 0.3\n"
                                      "[[process]]\nname = \"steady\"\ncommand = \"sleep\"\nargs = [\"300\"]\n"
                                      "[[process]]\nname = \"crasher\"\ncommand = \"sh\"\nargs = [\"-c\", \"echo boom; exit 3\"]\n"
                                      "restart = \"on-failure\"\nmax_restarts = 3\n");
  ChildProcess launch({kLaunch, file});
  const int status = launch.wait_exit(60);
  REQUIRE(status != -1);
  const std::string out = launch.output();
  INFO(out);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 1);  // a process it may no longer restart failed
  CHECK(started_pids(out, "crasher").size() == 4);
  CHECK(launch.occurrences("[crasher] boom") == 4);
  // Exponential backoff, capped at backoff_max_s.
  CHECK_THAT(out, Catch::Contains("restarting crasher in 0.10 s (restart 1 of 3)"));
  CHECK_THAT(out, Catch::Contains("restarting crasher in 0.20 s (restart 2 of 3)"));
  CHECK_THAT(out, Catch::Contains("restarting crasher in 0.30 s (restart 3 of 3)"));
  CHECK_THAT(out, Catch::Contains("crasher gave up after 3 restarts"));
  CHECK(gap::tools::testing::wait_gone(started_pids(out, "steady").at(0), 10));
}

TEST_CASE("restart = never: a failing process stops the stack with a non-zero exit", "[launch][process]") {
  const auto dir = temp_dir();
  ChildProcess launch({kLaunch, write(dir, "[launch]\nname = \"n\"\n[[process]]\nname = \"f\"\ncommand = \"false\"\n")});
  const int status = launch.wait_exit(60);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 1);
  // ...and a one-shot that succeeds ends the launch cleanly.
  ChildProcess ok({kLaunch, write(dir, "[launch]\nname = \"n\"\n[[process]]\nname = \"t\"\ncommand = \"true\"\n")});
  const int s2 = ok.wait_exit(60);
  REQUIRE(WIFEXITED(s2));
  CHECK(WEXITSTATUS(s2) == 0);
}

TEST_CASE("shutdown escalates SIGINT -> SIGTERM -> SIGKILL for stubborn children", "[launch][process]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  // Ignores SIGINT and SIGTERM; its loop also forks grandchildren in its process group.
  const std::string file = write(dir, "[launch]\nname = \"stubborn\"\nstop_timeout_s = 0.5\n"
                                      "[[process]]\nname = \"mule\"\ncommand = \"sh\"\n"
                                      "args = [\"-c\", \"trap '' INT TERM; echo up; while true; do sleep 0.05; done\"]\n");
  ChildProcess launch({kLaunch, file});
  REQUIRE(launch.wait_for("[mule] up", 30));
  const pid_t mule = started_pids(launch.output(), "mule").at(0);
  launch.signal(SIGINT);
  const int status = launch.wait_exit(60);
  REQUIRE(status != -1);
  const std::string out = launch.output();
  INFO(out);
  CHECK_THAT(out, Catch::Contains("stopping mule (pid " + std::to_string(mule) + ") with Interrupt"));
  CHECK_THAT(out, Catch::Contains("with Terminated"));
  CHECK_THAT(out, Catch::Contains("with Killed"));
  CHECK(gap::tools::testing::wait_gone(mule, 10));
  // The whole process group is gone (its orphans come to us as subreaper: reap them).
  for (int i = 0; i < 500 && kill(-mule, 0) == 0; ++i) {
    int st = 0;
    waitpid(-mule, &st, WNOHANG);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  CHECK(kill(-mule, 0) != 0);
}

TEST_CASE("no child survives gap-launch being killed with SIGKILL", "[launch][process]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  const std::string file = write(dir, "[launch]\nname = \"k\"\n"
                                      "[[process]]\nname = \"one\"\ncommand = \"sleep\"\nargs = [\"300\"]\n"
                                      "[[process]]\nname = \"two\"\ncommand = \"sleep\"\nargs = [\"300\"]\nrestart = \"always\"\n");
  ChildProcess launch({kLaunch, file});
  REQUIRE(launch.wait_for("started two", 30));
  const std::string out = launch.output();
  const pid_t one = started_pids(out, "one").at(0);
  const pid_t two = started_pids(out, "two").at(0);
  REQUIRE(!gap::tools::testing::process_gone(one));
  launch.signal(SIGKILL);
  REQUIRE(launch.wait_exit(30) != -1);
  CHECK(gap::tools::testing::wait_gone(one, 10));
  CHECK(gap::tools::testing::wait_gone(two, 10));
}

namespace {

/// Publishes SERVO_STATUS at 10 Hz in `state` for `seconds` (the test plays the servo).
void play_servo(lcm::LCM& lcm, int8_t state, int32_t faults, double seconds) {
  gap::servo_status_t st{};
  st.state = state;
  st.fault_flags = faults;
  static int64_t seq = 0;
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    st.seq = seq++;
    lcm.publish("SERVO_STATUS", &st);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

}  // namespace

TEST_CASE("health lines report a fault and its recovery and episode outcomes", "[launch][process][health]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  const std::string url = gap::tools::testing::unique_udpm_url(7);
  const std::string file = write(dir, "[launch]\nname = \"h\"\nlcm_url = \"" + url + "\"\nstop_timeout_s = 2\n"
                                      "[[process]]\nname = \"sleeper\"\ncommand = \"sleep\"\nargs = [\"300\"]\n");
  ChildProcess launch({kLaunch, "--health-interval", "1", file});
  REQUIRE(launch.wait_for("started sleeper", 30));
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  play_servo(lcm, gap::servo_status_t::STATE_TRACKING, 0, 1.0);
  play_servo(lcm, gap::servo_status_t::STATE_FAULT, gap::servo_status_t::FAULT_STATE_TIMEOUT, 1.0);
  play_servo(lcm, gap::servo_status_t::STATE_TRACKING, 0, 1.0);
  gap::episode_t e{};
  e.event = gap::episode_t::EVENT_STOP;
  e.episode = 3;
  e.task = "pick_place";
  e.seed = 7;
  e.success = 1;
  e.duration_s = 4.25;
  lcm.publish("EPISODE", &e);
  CHECK(launch.wait_for("[health] episode #3 pick_place seed 7: success in 4.2 s", 30));
  CHECK(launch.wait_for("[health] servo: recovered (TRACKING)", 30));
  CHECK(launch.wait_for("[health] health ", 30, 2));  // the summary, every second
  launch.signal(SIGTERM);
  REQUIRE(launch.wait_exit(60) != -1);
  const std::string out = launch.output();
  INFO(out);
  // Both ways, in order: the state change as it happened, the health judgement, then back.
  const auto to_fault = out.find("[health] servo: TRACKING -> FAULT (STATE_TIMEOUT)");
  const auto bad = out.find("[health] servo: BAD (FAULT");
  const auto to_tracking = out.find("[health] servo: FAULT -> TRACKING (after ");
  const auto recovered = out.find("[health] servo: recovered (TRACKING)");
  REQUIRE(to_fault != std::string::npos);
  REQUIRE(bad != std::string::npos);
  REQUIRE(to_tracking != std::string::npos);
  REQUIRE(recovered != std::string::npos);
  CHECK(to_fault < to_tracking);
  CHECK(bad < recovered);
  CHECK_THAT(out, Catch::Contains("servo TRACKING"));  // in a summary line
  // Stopping is not news: no health lines after the stop began.
  CHECK(out.find("[health]", out.find("received Terminated")) == std::string::npos);

  // --no-health: not one health line; --health-interval 0: changes but no summary.
  ChildProcess quiet({kLaunch, "--no-health", file});
  REQUIRE(quiet.wait_for("started sleeper", 30));
  play_servo(lcm, gap::servo_status_t::STATE_FAULT, 0, 0.6);
  quiet.signal(SIGTERM);
  REQUIRE(quiet.wait_exit(60) != -1);
  CHECK_THAT(quiet.output(), !Catch::Contains("[health]"));
  ChildProcess changes_only({kLaunch, "--health-interval", "0", file});
  REQUIRE(changes_only.wait_for("started sleeper", 30));
  play_servo(lcm, gap::servo_status_t::STATE_FAULT, 0, 0.6);
  CHECK(changes_only.wait_for("[health] servo: BAD (FAULT", 30));
  changes_only.signal(SIGTERM);
  REQUIRE(changes_only.wait_exit(60) != -1);
  CHECK_THAT(changes_only.output(), !Catch::Contains("[health] health "));
}

TEST_CASE("a flapping servo does not flood the health lines", "[launch][process][health]") {
  Subreaper subreaper;
  const auto dir = temp_dir();
  const std::string url = gap::tools::testing::unique_udpm_url(8);
  const std::string file = write(dir, "[launch]\nname = \"f\"\nlcm_url = \"" + url + "\"\nstop_timeout_s = 2\n"
                                      "[[process]]\nname = \"sleeper\"\ncommand = \"sleep\"\nargs = [\"300\"]\n");
  ChildProcess launch({kLaunch, "--health-interval", "0", file});
  REQUIRE(launch.wait_for("started sleeper", 30));
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  for (int i = 0; i < 25; ++i) {  // 50 state changes in about 5 s
    play_servo(lcm, gap::servo_status_t::STATE_FAULT, 0, 0.1);
    play_servo(lcm, gap::servo_status_t::STATE_TRACKING, 0, 0.1);
  }
  // The budget (20 per 10 s) held the rest back and says how many, once the 10 s are over.
  CHECK(launch.wait_for("more state changes in the last 10 s not shown", 30));
  launch.signal(SIGTERM);
  REQUIRE(launch.wait_exit(60) != -1);
  const std::string out = launch.output();
  INFO(out);
  CHECK(launch.occurrences("[health] servo:") <= 40);  // at most two budgets' worth
}
