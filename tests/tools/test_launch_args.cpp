// gap-launch arguments and includes: [args] with defaults, ${name} in strings, name=value on
// the command line, processes enabled by an argument, [[include]] with its own arguments;
// choices, conditionals ({ if, then, else } in values, arrays and defaults); every mistake a
// LaunchError (exit 2) naming the file and the argument.
#include <catch2/catch.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "child_process.hpp"
#include "gap/tools/launch_spec.hpp"

namespace fs = std::filesystem;
using gap::tools::LaunchArgs;
using gap::tools::LaunchError;
using gap::tools::LaunchSpec;
using gap::tools::parse_launch_text;
using gap::tools::testing::ChildProcess;

namespace {

const std::string kLaunch = std::string(GAP_BINARY_DIR) + "/bin/gap-launch";

fs::path temp_dir() {
  static int n = 0;
  const fs::path d = fs::temp_directory_path() / ("gap_launch_args_" + std::to_string(getpid()) + "_" + std::to_string(n++));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string write(const fs::path& path, const std::string& text) {
  std::ofstream(path) << text;
  return path.string();
}

const gap::tools::ProcessSpec& process(const LaunchSpec& s, const std::string& name) {
  for (const auto& p : s.processes)
    if (p.name == name) return p;
  FAIL("no process " << name);
  throw std::logic_error("unreachable");
}

std::string error_of_file(const std::string& file, const LaunchArgs& args) {
  try {
    gap::tools::load_launch_file(file, args);
  } catch (const LaunchError& e) {
    return e.what();
  }
  return "(no error)";
}

std::string error_of(const std::string& text, const LaunchArgs& args = {}) {
  try {
    parse_launch_text(text, "t.toml", args);
  } catch (const LaunchError& e) {
    return e.what();
  }
  return "(no error)";
}

// One stack for the simulator and for a CAN arm: the emulator only in a dry run, the driver's
// transport an argument.
const std::string kRobot = R"(
[args]
dry_run = true
transport = "unix:/tmp/gap-emu-${name}.sock"
name = "can"
checkpoint = { help = "the policy to run" }

[launch]
name = "arm-${name}"
log_dir = "logs/${name}"

[[process]]
name = "emulator"
enabled = "${dry_run}"
command = "gap-emu-can"
args = ["--listen", "/tmp/gap-emu-${name}.sock"]

[[process]]
name = "driver"
command = "gap-driver-can"
args = ["--config", "config/driver-can.toml", "--set", "bus.transport=${transport}"]
env = { GAP_NOTE = "$HOME stays, $${escaped} is literal" }
after = ["emulator"]

[[process]]
name = "infer"
command = "gap-infer"
args = ["--policy", "${checkpoint}"]
after = ["driver"]
)";

}  // namespace

TEST_CASE("launch args: defaults fill ${name} in strings and name=value overrides them", "[launch-args]") {
  const LaunchSpec dry = parse_launch_text(kRobot, "robot.toml", {{"checkpoint", "out/demo/gap.ckpt"}});
  CHECK(dry.name == "arm-can");
  CHECK(dry.log_dir == "logs/can");
  REQUIRE(dry.processes.size() == 3);
  CHECK(process(dry, "emulator").args.at(1) == "/tmp/gap-emu-can.sock");
  // A default may use other arguments.
  CHECK(process(dry, "driver").args.at(3) == "bus.transport=unix:/tmp/gap-emu-can.sock");
  CHECK(process(dry, "infer").args.at(1) == "out/demo/gap.ckpt");
  // Only ${...} is special: a lone $ stays, $$ is one $.
  CHECK(process(dry, "driver").env.at("GAP_NOTE") == "$HOME stays, ${escaped} is literal");
  CHECK(dry.arguments.at("dry_run") == "true");
  CHECK(dry.arguments.at("checkpoint") == "out/demo/gap.ckpt");

  // The same file on the arm: one argument drops the emulator and the driver's dependency on it.
  const LaunchSpec arm =
      parse_launch_text(kRobot, "robot.toml", {{"dry_run", "false"}, {"transport", "can:can0"}, {"checkpoint", "a b.ckpt"}});
  REQUIRE(arm.processes.size() == 2);
  CHECK(arm.processes[0].name == "driver");
  CHECK(arm.processes[0].after.empty());
  CHECK(arm.processes[0].args.at(3) == "bus.transport=can:can0");
  CHECK(process(arm, "infer").args.at(1) == "a b.ckpt");  // a value is one argument, spaces and all
}

TEST_CASE("launch args: unknown or missing arguments and bad references are errors naming them", "[launch-args]") {
  CHECK_THAT(error_of(kRobot, {{"checkpoint", "x"}, {"bogus", "1"}}),
             Catch::Contains("t.toml") && Catch::Contains("unknown argument 'bogus'") && Catch::Contains("checkpoint, dry_run, name, transport"));
  CHECK_THAT(error_of(kRobot), Catch::Contains("t.toml") && Catch::Contains("argument 'checkpoint' has no default") &&
                                   Catch::Contains("checkpoint=VALUE") && Catch::Contains("the policy to run"));
  const std::string one = "[launch]\nname = \"x\"\n[[process]]\nname = \"a\"\ncommand = \"true\"\n";
  CHECK_THAT(error_of(one + "args = [\"${nope}\"]\n"),
             Catch::Contains("process[1].args[1]") && Catch::Contains("undeclared argument 'nope'"));
  CHECK_THAT(error_of(one + "args = [\"${open\"]\n"), Catch::Contains("unclosed '${'"));
  CHECK_THAT(error_of("[args]\na = \"${b}\"\nb = \"${a}\"\n" + one), Catch::Contains("refer to each other"));
  CHECK_THAT(error_of("[args]\n\"bad name\" = \"1\"\n" + one), Catch::Contains("argument name 'bad name'"));
  CHECK_THAT(error_of("[args]\na = [1]\n" + one), Catch::Contains("[args] a"));
  CHECK_THAT(error_of("[args]\na = { default = \"1\", helpp = \"x\" }\n" + one), Catch::Contains("unknown key 'helpp'"));
  CHECK_THAT(error_of(one + "enabled = \"maybe\"\n"), Catch::Contains("enabled") && Catch::Contains("maybe"));
  CHECK_THAT(error_of("[launch]\nname = \"x\"\n[[process]]\nname = \"a\"\ncommand = \"true\"\nenabled = false\n"),
             Catch::Contains("every process is disabled"));
  // A file without [args] takes no arguments.
  CHECK_THAT(error_of(one, {{"a", "1"}}), Catch::Contains("unknown argument 'a'") && Catch::Contains("declares none"));

  // name=value words from the command line.
  CHECK(gap::tools::parse_launch_args({"a=1", "b=x=y", "c="}) == LaunchArgs{{"a", "1"}, {"b", "x=y"}, {"c", ""}});
  CHECK_THROWS_WITH(gap::tools::parse_launch_args({"novalue"}), Catch::Contains("'novalue'") && Catch::Contains("name=value"));
  CHECK_THROWS_WITH(gap::tools::parse_launch_args({"a=1", "a=2"}), Catch::Contains("'a' given twice"));
  CHECK_THROWS_WITH(gap::tools::parse_launch_args({"=1"}), Catch::Contains("name=value"));
}

TEST_CASE("launch args: choices refuse any other value from the command line or the file", "[launch-args]") {
  const std::string text = R"(
[args]
arm = { default = "can", choices = ["can", "serial"], help = "the arm's bus" }
dry_run = { default = true, choices = [true, false] }
[launch]
name = "c-${arm}"
[[process]]
name = "a"
command = "true"
enabled = "${dry_run}"
[[process]]
name = "b"
command = "true"
)";
  CHECK(parse_launch_text(text, "t.toml").name == "c-can");
  CHECK(parse_launch_text(text, "t.toml", {{"arm", "serial"}, {"dry_run", "false"}}).processes.size() == 1);
  CHECK_THAT(error_of(text, {{"arm", "foo"}}),
             Catch::Contains("t.toml") && Catch::Contains("arm=foo") && Catch::Contains("expected one of can, serial"));
  CHECK_THAT(error_of(text, {{"dry_run", "yes"}}), Catch::Contains("dry_run=yes: expected one of true, false"));
  // A default outside its own choices is the file's mistake, said as such.
  CHECK_THAT(error_of("[args]\na = { default = \"x\", choices = [\"y\"] }\n[launch]\nname = \"n\"\n[[process]]\nname = \"p\"\ncommand = \"true\"\n"),
             Catch::Contains("[args] a") && Catch::Contains("a=x: expected one of y"));
  CHECK_THAT(error_of("[args]\na = { default = \"x\", choices = [] }\n"), Catch::Contains("choices must be a non-empty array"));
  CHECK_THAT(error_of("[args]\na = { default = \"x\", choices = [[1]] }\n"), Catch::Contains("choices must be strings"));
}

TEST_CASE("launch conditionals: if then else picks values and spliced words and defaults", "[launch-args]") {
  // One driver for the dry run and the arm: the words of the branch taken, the rest as written.
  const std::string text = R"(
[args]
dry_run = { default = true, choices = [true, false] }
realtime = false
bus = { default = { if = "${dry_run}", then = "/tmp/emu" }, help = "the arm's CAN interface" }
device = { default = { if = "${dry_run}", then = "script.txt", else = "/dev/input/pad" } }

[launch]
name = "c"
log_dir = { if = "${dry_run}", then = "logs/dry" }

[[process]]
name = "driver"
command = "gap-driver-can"
args = ["--config", "d.toml",
        { if = "${dry_run}", then = ["--set", "bus.transport=unix:${bus}",
                                     "--set", "safety.command_expiry_ms=500"], else = ["--set", "bus.transport=can:${bus}"] },
        { if = "${realtime}", then = "--realtime" },
        { if = "${dry_run}", then = { if = "${realtime}", then = "--both", else = ["--dry", "--slow"] } }]
restart = { if = "${dry_run}", then = "never", else = "on-failure" }
env = { if = "${dry_run}", then = { DRY = "1" } }

[[process]]
name = "teleop"
command = "gap-teleop"
args = ["--device", "${device}"]
after = ["driver"]
)";
  const LaunchSpec dry = parse_launch_text(text, "t.toml");
  CHECK(dry.log_dir == "logs/dry");
  CHECK(process(dry, "driver").args ==
        std::vector<std::string>{"--config", "d.toml", "--set", "bus.transport=unix:/tmp/emu", "--set",
                                 "safety.command_expiry_ms=500", "--dry", "--slow"});
  CHECK(process(dry, "driver").restart == gap::tools::RestartPolicy::kNever);
  CHECK(process(dry, "driver").env.at("DRY") == "1");
  CHECK(process(dry, "teleop").args.at(1) == "script.txt");
  CHECK(dry.arguments.at("bus") == "/tmp/emu");

  const LaunchSpec arm = parse_launch_text(text, "t.toml", {{"dry_run", "false"}, {"realtime", "true"}, {"bus", "can0"}});
  CHECK(arm.log_dir.empty());  // no branch: the key is left out, as if not written
  CHECK(process(arm, "driver").args ==
        std::vector<std::string>{"--config", "d.toml", "--set", "bus.transport=can:can0", "--realtime"});
  CHECK(process(arm, "driver").restart == gap::tools::RestartPolicy::kOnFailure);
  CHECK(process(arm, "driver").env.empty());
  CHECK(process(arm, "teleop").args.at(1) == "/dev/input/pad");

  // A default with no branch for this case makes the argument required, said with the condition.
  CHECK_THAT(error_of(text, {{"dry_run", "false"}}),
             Catch::Contains("argument 'bus' is required when dry_run=false") && Catch::Contains("pass bus=VALUE") &&
                 Catch::Contains("the arm's CAN interface"));

  // Branches of a default may be conditionals: required only when both say so.
  const std::string one = "[launch]\nname = \"x\"\n[[process]]\nname = \"a\"\ncommand = \"true\"\n";
  const std::string nested = "[args]\nuse = true\ndry = true\n"
                             "dev = { default = { if = \"${use}\", then = { if = \"${dry}\", then = \"script\" }, else = \"-\" } }\n" + one;
  CHECK(parse_launch_text(nested, "t.toml").arguments.at("dev") == "script");
  CHECK(parse_launch_text(nested, "t.toml", {{"use", "false"}, {"dry", "false"}}).arguments.at("dev") == "-");
  CHECK_THAT(error_of(nested, {{"dry", "false"}}), Catch::Contains("argument 'dev' is required when dry=false"));
  CHECK_THAT(error_of("[args]\na = { default = { if = true, then = { if = true } } }\n" + one), Catch::Contains("needs then or else"));
  CHECK_THAT(error_of(one + "args = [{ if = \"maybe\", then = \"x\" }]\n"),
             Catch::Contains("process[1].args[1]") && Catch::Contains("if = \"maybe\": expected true or false"));
  CHECK_THAT(error_of(one + "args = [{ if = true, than = \"x\" }]\n"), Catch::Contains("unknown key 'than'"));
  CHECK_THAT(error_of(one + "args = [{ if = true }]\n"), Catch::Contains("needs then or else"));
  CHECK_THAT(error_of("[args]\na = { default = { then = \"x\" } }\n" + one), Catch::Contains("[args] a") && Catch::Contains("needs if"));
  CHECK_THAT(error_of("[args]\na = { default = { if = \"${b}\", then = \"x\" } }\nb = \"perhaps\"\n" + one),
             Catch::Contains("[args] a") && Catch::Contains("expected true or false"));
}

TEST_CASE("launch includes: processes and [launch] merge and each include gets its own arguments", "[launch-args]") {
  const fs::path dir = temp_dir();
  fs::create_directories(dir / "parts");
  write(dir / "parts" / "camera.toml", R"(
# A fragment: no name of its own, one argument without a default.
[args]
which = { help = "wrist or front" }
rate = "30"

[launch]
stop_timeout_s = 5.0
lcm_url = "udpm://239.255.76.67:7667?ttl=0"

[[process]]
name = "camera-${which}"
command = "gap-camera"
args = ["--set", "camera.${which}.rate=${rate}"]
)");
  write(dir / "parts" / "servo.toml", "[[process]]\nname = \"servo\"\ncommand = \"gap-servo\"\n");
  const std::string main = write(dir / "stack.toml", R"(
[args]
rate = "15"

[launch]
name = "stack"
lcm_url = "udpm://239.255.76.67:7667?ttl=1"

[[include]]
file = "parts/camera.toml"
args = { which = "wrist", rate = "${rate}" }

[[include]]
file = "parts/camera.toml"
args = { which = "front" }

[[include]]
file = "parts/servo.toml"

[[process]]
name = "infer"
command = "gap-infer"
after = ["servo", "camera-wrist"]
)");
  const LaunchSpec s = gap::tools::load_launch_file(main, {{"rate", "10"}});
  CHECK(s.name == "stack");
  CHECK(s.lcm_url == "udpm://239.255.76.67:7667?ttl=1");  // the including file wins
  CHECK(s.stop_timeout_s == 5.0);                         // the included file's, where it says nothing
  REQUIRE(s.processes.size() == 4);
  CHECK(process(s, "camera-wrist").args.at(1) == "camera.wrist.rate=10");
  CHECK(process(s, "camera-front").args.at(1) == "camera.front.rate=30");
  CHECK(s.processes.back().name == "infer");

  // An include chosen by an argument: its file name, or whether it is there at all.
  const std::string chosen = write(dir / "chosen.toml", R"(
[args]
which = "servo"
extra = false
[launch]
name = "chosen"
[[include]]
file = "parts/${which}.toml"
[[include]]
if = "${extra}"
then = { file = "parts/camera.toml", args = { which = "wrist" } }
)");
  CHECK(gap::tools::load_launch_file(chosen).processes.size() == 1);
  CHECK(gap::tools::load_launch_file(chosen, {{"extra", "true"}}).processes.size() == 2);
  CHECK_THAT(error_of_file(chosen, {{"which", "none"}}), Catch::Contains("parts/none.toml") && Catch::Contains("cannot read"));

  // The simple form: a list of files (relative to the including file).
  const std::string simple = write(dir / "simple.toml", "include = [\"parts/servo.toml\"]\n[launch]\nname = \"s\"\n");
  CHECK(gap::tools::load_launch_file(simple).processes.at(0).name == "servo");

  // Mistakes name the file they are in.
  auto error_in = [&](const std::string& text) {
    const std::string f = write(dir / "bad.toml", text);
    try {
      gap::tools::load_launch_file(f);
    } catch (const LaunchError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  CHECK_THAT(error_in("[launch]\nname = \"b\"\n[[include]]\nfile = \"parts/camera.toml\"\n"),
             Catch::Contains("camera.toml") && Catch::Contains("argument 'which' has no default"));
  CHECK_THAT(error_in("[launch]\nname = \"b\"\n[[include]]\nfile = \"parts/camera.toml\"\nargs = { which = \"w\", fps = \"1\" }\n"),
             Catch::Contains("camera.toml") && Catch::Contains("unknown argument 'fps'"));
  CHECK_THAT(error_in("include = [\"parts/none.toml\"]\n[launch]\nname = \"b\"\n"),
             Catch::Contains("bad.toml") && Catch::Contains("parts/none.toml") && Catch::Contains("cannot read"));
  CHECK_THAT(error_in("include = [\"parts/servo.toml\", \"parts/servo.toml\"]\n[launch]\nname = \"b\"\n"),
             Catch::Contains("servo.toml") && Catch::Contains("duplicate process name"));
  CHECK_THAT(error_in("[launch]\nname = \"b\"\n[[include]]\nfiles = \"x\"\n"), Catch::Contains("unknown key 'files'"));
  // TOML puts a key after [launch] into [launch]: said so, not "unknown key".
  CHECK_THAT(error_in("[launch]\nname = \"b\"\ninclude = [\"parts/servo.toml\"]\n"),
             Catch::Contains("before [launch]"));
  CHECK_THAT(error_in("include = \"parts/servo.toml\"\n[launch]\nname = \"b\"\n"), Catch::Contains("include must be an array"));
  write(dir / "parts" / "loop_a.toml", "include = [\"loop_b.toml\"]\n[[process]]\nname = \"a\"\ncommand = \"true\"\n");
  write(dir / "parts" / "loop_b.toml", "include = [\"loop_a.toml\"]\n");
  CHECK_THAT(error_in("include = [\"parts/loop_a.toml\"]\n[launch]\nname = \"b\"\n"),
             Catch::Contains("include cycle") && Catch::Contains("loop_a.toml") && Catch::Contains("loop_b.toml"));
  fs::remove_all(dir);
}

TEST_CASE("gap-launch FILE name=value runs the stack with the values and refuses unknown arguments with exit 2",
          "[launch-args][process]") {
  const fs::path dir = temp_dir();
  const std::string file = write(dir / "echo.toml", R"(
[args]
word = "default"
[launch]
name = "echo"
lcm_url = ")" + gap::tools::testing::unique_udpm_url(7) + R"("
[[process]]
name = "say"
command = "sh"
args = ["-c", "echo said ${word}"]
)");
  {
    ChildProcess run({kLaunch, file, "word=hello world"});
    const int status = run.wait_exit(60);
    INFO(run.output());
    REQUIRE(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 0);  // a one-shot that succeeds ends the launch cleanly
    CHECK_THAT(run.output(), Catch::Contains("[say] said hello world"));
  }
  {
    ChildProcess check({kLaunch, "--check", file});
    const int status = check.wait_exit(60);
    INFO(check.output());
    REQUIRE(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 0);
    CHECK_THAT(check.output(), Catch::Contains("word=default"));
  }
  for (const std::vector<std::string>& bad : {std::vector<std::string>{kLaunch, file, "wrod=x"},
                                              std::vector<std::string>{kLaunch, "--check", file, "word"}}) {
    ChildProcess run(bad);
    const int status = run.wait_exit(60);
    const std::string out = run.output();
    INFO(out);
    REQUIRE(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 2);
    CHECK(std::count(out.begin(), out.end(), '\n') == 1);  // one clear line
    CHECK_THAT(out, Catch::StartsWith("gap-launch: "));
    CHECK_THAT(out, !Catch::Contains("started"));
  }
  fs::remove_all(dir);
}
