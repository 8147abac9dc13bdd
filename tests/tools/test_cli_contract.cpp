// The command-line contract of every executable (docs/DEVELOPING.md, "Command-line contract"):
// each gap-* in build/bin, found at test time so a new one is covered without editing this
// file, and each of its subcommands (from its --help), run in an empty working directory
// (also its $HOME and $TMPDIR) on an LCM URL of its own:
//   --help                    exit 0, prints a usage, writes nothing, returns at once (no work);
//   an unknown option         exit 2, one line on stderr naming it (first, before "X is required");
//   a bad numeric value       exit 2, one line; the output paths it was given are not created;
//   --print-config (if any)   exit 0 without the run's required inputs, writes nothing.
// Then the edges issue 19 found, one by one.
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gap/episode_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include "gap/common/child_process.hpp"
#include "run_process.hpp"

extern char** environ;

namespace fs = std::filesystem;

namespace {

const fs::path kBin = fs::path(GAP_BINARY_DIR) / "bin";
const fs::path kSource = fs::path(GAP_SOURCE_DIR);

// Executables that cannot follow the walk, each with why. Keep it empty where possible.
const std::vector<std::string> kSkip = {};

// Seconds a --help or a usage error may take: a torch-linked binary loads ~300 MB of
// libraries, which a loaded 2-core VM can stretch to seconds; work (a benchmark, a driver
// waiting for its bus) takes far longer or never ends.
constexpr double kQuickS = 30.0;

struct Run {
  int code = -1;
  bool timed_out = false;
  double seconds = 0;
  std::string out, err;
  std::vector<std::string> left_behind;  ///< what the run left in its empty working directory
};

/// A fresh empty directory per run, and a scratch one beside it for the captured output.
class Sandbox {
 public:
  Sandbox() {
    root_ = fs::temp_directory_path() / ("gap_cli_contract_" + std::to_string(getpid()));
    fs::create_directories(root_);
  }
  ~Sandbox() {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  Sandbox(const Sandbox&) = delete;
  Sandbox& operator=(const Sandbox&) = delete;

  /// `argv` in a new empty directory, which is also its cwd, $HOME and $TMPDIR; stdin from
  /// /dev/null; killed (its whole group) after `limit_s`. `{dir}` in an argument is replaced
  /// by that directory.
  /// A directory beside the runs' for inputs a test prepares (made if needed).
  fs::path scratch(const std::string& name) const {
    const fs::path p = root_ / ("scratch-" + name);
    fs::create_directories(p);
    return p;
  }

  Run run(std::vector<std::string> argv, double limit_s = kQuickS) {
    const fs::path dir = root_ / ("run" + std::to_string(++n_));
    const fs::path out = root_ / ("out" + std::to_string(n_)), err = root_ / ("err" + std::to_string(n_));
    fs::create_directories(dir);
    for (auto& a : argv)
      for (size_t p = a.find("{dir}"); p != std::string::npos; p = a.find("{dir}")) a.replace(p, 5, dir.string());
    gap::ChildSpec spec;
    // ChildSpec sends stdout and stderr to one file; the shell splits stderr off and enters the directory.
    spec.argv = {"/bin/sh", "-c", "cd \"$1\" || exit 126; e=$2; shift 2; exec \"$@\" 2>\"$e\"", "sh", dir.string(),
                 err.string()};
    spec.argv.insert(spec.argv.end(), argv.begin(), argv.end());
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string kv = *e;
      if (kv.rfind("HOME=", 0) != 0 && kv.rfind("TMPDIR=", 0) != 0 && kv.rfind("LCM_DEFAULT_URL=", 0) != 0)
        spec.env.push_back(kv);
    }
    spec.env.push_back("HOME=" + dir.string());
    spec.env.push_back("TMPDIR=" + dir.string());
    // In-process only: nothing here needs the bus, and a process that wrongly starts work
    // then disturbs no one (and waits, which the time limit catches).
    spec.env.push_back("LCM_DEFAULT_URL=memq://");
    spec.own_group = true;
    spec.death_signal = SIGKILL;
    spec.output = out.string();
    spec.stdin_null = true;
    Run r;
    const auto t0 = std::chrono::steady_clock::now();
    {
      gap::ChildProcess child(spec);
      const auto deadline = t0 + std::chrono::duration<double>(limit_s);
      while (child.poll() < 0 && std::chrono::steady_clock::now() < deadline)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      r.timed_out = child.poll() < 0;
      r.code = r.timed_out ? child.stop(SIGKILL, 5.0) : child.poll();
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    r.out = gap::testing::read_file(out.string());
    r.err = gap::testing::read_file(err.string());
    for (const auto& e : fs::recursive_directory_iterator(dir)) r.left_behind.push_back(e.path().string());
    return r;
  }

 private:
  fs::path root_;
  int n_ = 0;
};

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& a : v) s += (s.empty() ? "" : " ") + a;
  return s;
}

/// One command to walk: an executable, or an executable and one of its subcommands.
struct Command {
  std::vector<std::string> argv;  ///< full path of the executable, then the subcommand
  Run help_run;                   ///< its --help, run in a sandbox
  std::string help;               ///< what that printed
  std::string name() const {
    std::vector<std::string> v = argv;
    v[0] = fs::path(v[0]).filename().string();
    return join(v);
  }
};

/// Subcommand names from CLI11's "Subcommands:" section (two-space indent, then the name).
std::vector<std::string> subcommands_in(const std::string& help) {
  std::vector<std::string> names;
  std::istringstream in(help);
  bool inside = false;
  static const std::regex entry(R"(^  ([a-z][a-z0-9_-]*)(\s{2,}.*)?$)");
  for (std::string line; std::getline(in, line);) {
    if (line == "Subcommands:") {
      inside = true;
      continue;
    }
    if (!inside) continue;
    if (line.empty() || line[0] != ' ') break;
    std::smatch m;
    if (std::regex_match(line, m, entry)) names.push_back(m[1]);
  }
  return names;
}

/// Every gap-* executable in build/bin, and their subcommands, each with its --help.
std::vector<Command> commands(Sandbox& box) {
  std::vector<std::string> exes;
  for (const auto& e : fs::directory_iterator(kBin)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("gap-", 0) != 0 || !e.is_regular_file() || access(e.path().c_str(), X_OK) != 0) continue;
    if (std::find(kSkip.begin(), kSkip.end(), name) != kSkip.end()) continue;
    exes.push_back(e.path().string());
  }
  std::sort(exes.begin(), exes.end());
  std::vector<Command> all;
  for (const auto& exe : exes) {
    Run top = box.run({exe, "--help"});
    const auto subs = subcommands_in(top.out);
    all.push_back({{exe}, top, top.out});
    for (const auto& sub : subs) {
      Run r = box.run({exe, sub, "--help"});
      all.push_back({{exe, sub}, r, r.out});
    }
  }
  return all;
}

std::vector<std::string> with(std::vector<std::string> argv, const std::vector<std::string>& more) {
  argv.insert(argv.end(), more.begin(), more.end());
  return argv;
}

/// stderr is one non-empty line.
bool one_line(const std::string& err) {
  std::string s = err;
  while (!s.empty() && s.back() == '\n') s.pop_back();
  return !s.empty() && s.find('\n') == std::string::npos;
}

/// The first option whose help shows a number (CLI11: "--epochs INT", "--rate FLOAT=30").
std::string numeric_option(const std::string& help) {
  static const std::regex opt(R"(^\s+(?:-\w,)?(--[a-z0-9][a-z0-9_-]*) (INT|UINT|FLOAT|NUMBER)\b.*)");
  std::istringstream in(help);
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (std::regex_match(line, m, opt)) return m[1];
  }
  return {};
}

/// The options that name something a run writes (--out, --dir, --record, --plot-out, ...).
std::vector<std::string> output_options(const std::string& help) {
  static const std::regex opt(R"(^\s+(?:-\w,)?(--(?:out|output|dir|record|[a-z-]*-out|out-[a-z-]*)) TEXT\b.*)");
  std::vector<std::string> found;
  std::istringstream in(help);
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (std::regex_match(line, m, opt)) found.push_back(m[1]);
  }
  return found;
}

bool lists(const std::string& help, const std::string& flag) {
  return help.find("  " + flag + " ") != std::string::npos || help.find("  " + flag + "\n") != std::string::npos;
}

/// The report of one run, for INFO.
std::string report(const std::string& what, const Run& r) {
  std::ostringstream s;
  s << what << ": exit " << r.code << (r.timed_out ? " (killed: too slow)" : "") << " after " << r.seconds
    << " s\n--- stdout (" << r.out.size() << " bytes):\n"
    << r.out.substr(0, 600) << "\n--- stderr:\n"
    << r.err.substr(0, 1200) << "\n--- left behind: " << join(r.left_behind);
  return s.str();
}

void check_usage_error(const std::string& what, const Run& r, const std::string& names) {
  INFO(report(what, r));
  CHECK_FALSE(r.timed_out);
  CHECK(r.code == 2);
  CHECK(one_line(r.err));
  CHECK_THAT(r.err, Catch::Contains(names));
  CHECK_THAT(r.err, !Catch::Contains("frame #") && !Catch::Contains("Exception raised from"));
  CHECK(r.left_behind.empty());
}

}  // namespace

TEST_CASE("every executable prints its usage for --help and exits 0 at once without writing anything", "[tools][cli]") {
  Sandbox box;
  const auto cmds = commands(box);
  REQUIRE(cmds.size() >= 20);  // build/bin was found and filled
  for (const auto& c : cmds) {
    const Run& r = c.help_run;
    INFO(report(c.name() + " --help", r));
    CHECK_FALSE(r.timed_out);
    CHECK(r.code == 0);
    std::string lower = r.out;
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char ch) { return std::tolower(ch); });
    CHECK_THAT(lower, Catch::Contains("usage"));
    CHECK(r.left_behind.empty());
  }
}

TEST_CASE("every executable exits 2 on an unknown option with one line naming it", "[tools][cli]") {
  Sandbox box;
  for (const auto& c : commands(box)) {
    const Run r = box.run(with(c.argv, {"--no-such-option-19"}));
    check_usage_error(c.name() + " --no-such-option-19", r, "--no-such-option-19");
    CHECK(r.out.empty());
  }
}

TEST_CASE("every executable exits 2 on a bad numeric value and creates none of its output paths unless --help is given too", "[tools][cli]") {
  Sandbox box;
  int checked = 0;
  for (const auto& c : commands(box)) {
    const std::string opt = numeric_option(c.help);
    if (opt.empty()) continue;  // it takes no number
    std::vector<std::string> argv = c.argv;
    // Output paths first, inside the (empty) working directory: a run that starts anyway
    // would create them there.
    for (const auto& out : output_options(c.help)) argv = with(argv, {out, "{dir}/made-by" + out});
    argv = with(argv, {opt, "x19"});
    const Run r = box.run(argv);
    check_usage_error(c.name() + " ... " + opt + " x19", r, opt);
    // --help wins over the mistake (CLI11 alone runs validators first) and still writes nothing.
    const Run help = box.run(with(argv, {"--help"}));
    INFO(report(c.name() + " ... " + opt + " x19 --help", help));
    CHECK(help.code == 0);
    CHECK(help.left_behind.empty());
    ++checked;
  }
  CHECK(checked >= 20);
}

TEST_CASE("every executable with --print-config prints the configuration without the run's required inputs and writes nothing", "[tools][cli]") {
  Sandbox box;
  int checked = 0;
  for (const auto& c : commands(box)) {
    // A command that must be given a subcommand prints its configuration through one.
    const bool needs_sub = c.help.find(" SUBCOMMAND") != std::string::npos && c.help.find("[SUBCOMMAND]") == std::string::npos;
    if (!lists(c.help, "--print-config") || needs_sub) continue;
    const Run r = box.run(with(c.argv, {"--print-config"}));
    INFO(report(c.name() + " --print-config", r));
    CHECK_FALSE(r.timed_out);
    CHECK(r.code == 0);
    CHECK_FALSE(r.out.empty());
    CHECK(r.left_behind.empty());
    ++checked;
  }
  CHECK(checked >= 10);
}

// The edges issue 19 listed, each as it was found.
TEST_CASE("an unknown option is reported before a missing required one", "[tools][cli]") {
  Sandbox box;
  const std::vector<std::vector<std::string>> cases = {
      {"gap-train", "policy", "--bogus"}, {"gap-train-policy", "--bogus"}, {"gap-echo", "--bogus"}};
  for (const auto& args : cases) {
    const Run r = box.run(with({(kBin / args[0]).string()}, {args.begin() + 1, args.end()}));
    check_usage_error(join(args), r, "unknown option --bogus");
  }
  const Run epochs = box.run({(kBin / "gap-train").string(), "policy", "--epochs", "x"});
  check_usage_error("gap-train policy --epochs x", epochs, "--epochs");
}

TEST_CASE("a missing checkpoint is one line and exit 2 in gap-eval and gap-infer and gap-train probe and leaves no output", "[tools][cli]") {
  Sandbox box;
  const Run eval = box.run({(kBin / "gap-eval").string(), "--policy", "{dir}/missing.ckpt", "--episodes", "1", "--out", "{dir}/eval"});
  check_usage_error("gap-eval --policy missing.ckpt", eval, "missing.ckpt");
  const Run infer = box.run({(kBin / "gap-infer").string(), "--checkpoint", "{dir}/missing.ckpt"});
  check_usage_error("gap-infer --checkpoint missing.ckpt", infer, "missing.ckpt");
  const Run probe = box.run({(kBin / "gap-train").string(), "probe", "--policy", "{dir}/missing.ckpt", "--data", "{dir}"});
  check_usage_error("gap-train probe --policy missing.ckpt", probe, "missing.ckpt");
  const Run help = box.run({(kBin / "gap-eval").string(), "reliance", "--policy", "{dir}/missing.ckpt", "--help"});
  INFO(report("gap-eval reliance --policy missing.ckpt --help", help));
  CHECK(help.code == 0);  // --help wins over a file that must exist
  CHECK_THAT(help.out, Catch::Contains("Usage: gap-eval reliance"));
}

TEST_CASE("gap-train dataset on a missing log path exits 2 and writes no dataset", "[tools][cli]") {
  Sandbox box;
  const Run r = box.run({(kBin / "gap-train").string(), "dataset", "--logs", "{dir}/nope", "--out", "{dir}/ds"});
  check_usage_error("gap-train dataset --logs nope", r, "nope");
}

TEST_CASE("gap-record and gap-collect on a directory they cannot create exit 2 with one line", "[tools][cli]") {
  Sandbox box;
  const Run record = box.run({(kBin / "gap-record").string(), "--dir", "/proc/nope", "--duration-s", "1"});
  check_usage_error("gap-record --dir /proc/nope", record, "/proc/nope");
  const Run collect = box.run({(kBin / "gap-collect").string(), "--episodes", "1", "--out", "/proc/nope"});
  check_usage_error("gap-collect --out /proc/nope", collect, "/proc/nope");
}

TEST_CASE("a driver without --config says that it needs one", "[tools][cli]") {
  Sandbox box;
  for (const char* driver : {"gap-driver-can", "gap-driver-serial"}) {
    const Run r = box.run({(kBin / driver).string()});
    check_usage_error(driver, r, "--config is required");
  }
}

// Issue 19: every executable that takes a named input says in one line, with exit 2, that it
// is not there (or not what it must be), and writes nothing: the output paths on the line
// are inside the run's empty directory, which must stay empty.
TEST_CASE("a named input that does not exist is exit 2 in one line with no output in every executable that takes one", "[tools][cli]") {
  Sandbox box;
  const std::string any_file = (kSource / "README.md").string();  // exists: gets past CLI11's ExistingFile
  const std::string grid = (kSource / "config" / "study.toml").string();
  const std::vector<std::vector<std::string>> cases = {
      {"gap-train", "dataset", "--logs", "{dir}/nope", "--out", "{dir}/ds"},
      {"gap-train", "phases", "--data", "{dir}/nope", "--plot", "0", "--plot-out", "{dir}/p.png"},
      {"gap-train", "export", "--format", "npz", "--data", "{dir}/nope", "--out", "{dir}/ex"},
      {"gap-train", "policy", "--data", "{dir}/nope", "--out", "{dir}/p.ckpt"},
      {"gap-train-policy", "--data", "{dir}/nope", "--out", "{dir}/p.ckpt"},
      {"gap-train", "probe", "--policy", any_file, "--data", "{dir}/nope"},
      {"gap-train-probe", "--policy", any_file, "--data", "{dir}/nope"},
      {"gap-train", "synthetic", "--config", "{dir}/nope.toml", "--out", "{dir}/s.lcmlog"},
      {"gap-eval", "--policy", "{dir}/nope.ckpt", "--out", "{dir}/eval"},
      {"gap-eval", "--policy", "expert", "--set", "sim.robot=\"{dir}/nope.toml\"", "--out", "{dir}/eval"},
      {"gap-eval", "--live", "--policy", "expert", "--config-dir", "{dir}/nope", "--out", "{dir}/eval"},
      {"gap-eval", "probe", "--policy", any_file, "--data", "{dir}/nope", "--out", "{dir}/probe"},
      {"gap-eval", "reliance", "--policy", any_file, "--data", "{dir}/nope", "--out", "{dir}/rel"},
      {"gap-eval", "intervention", "--base", "{dir}/nope.ckpt", "--switch", any_file, "--out", "{dir}/eval"},
      {"gap-infer", "--checkpoint", "{dir}/nope.ckpt"},
      {"gap-infer", "--config", "{dir}/nope.toml"},
      {"gap-sim", "--set", "sim.robot=\"{dir}/nope.toml\""},
      {"gap-servo", "--set", "servo.robot=\"{dir}/nope.toml\""},
      {"gap-study", "run", "{dir}/nope.toml", "--out", "{dir}/s"},
      {"gap-study", "run", grid, "--out", "{dir}/s", "--bin", "{dir}/nope"},
      {"gap-study", "plan", grid, "--out", "{dir}/s", "--bin", "{dir}/nope"},
      {"gap-study", "gather", "{dir}/nope"},
      {"gap-collect", "--config", "{dir}/nope.toml", "--out", "{dir}/c"},
      {"gap-collect", "--episodes", "1", "--out", "{dir}/c", "--set", "sim.robot=\"{dir}/nope.toml\""},
      {"gap-collect", "--episodes", "1", "--out", "{dir}/c", "--set", "sim.models_dir=\"{dir}/nope\""},
      {"gap-collect", "--live", "--logger", "{dir}/nope", "--out", "{dir}/c"},
      {"gap-record", "--dir", "{dir}/rec", "--duration-s", "1", "--external-logger", "--logger", "{dir}/nope"},
      {"gap-bench", "eval", "--checkpoint", "{dir}/nope.ckpt", "--work", "{dir}/w"},
      {"gap-bench", "infer", "--cpu-small", "{dir}/nope.ckpt", "--work", "{dir}/w"},
      {"gap-bench", "train", "--python", "{dir}/nope", "--scratch", "{dir}/w"},
      {"gap-bench", "camera", "--source", "file:{dir}/nope.mjpg"},
  };
  for (const auto& args : cases) {
    const Run r = box.run(with({(kBin / args[0]).string()}, {args.begin() + 1, args.end()}));
    check_usage_error(join(args), r, "nope");
    CHECK(r.out.empty());
  }
  // A directory that is not a dataset (no manifest.json) is not what --data must be.
  const Run empty = box.run({(kBin / "gap-train").string(), "phases", "--data", "{dir}"});
  check_usage_error("gap-train phases --data EMPTY_DIR", empty, "no manifest.json");
}

namespace {

/// Exit 1 (a runtime failure), one line naming `names`, no backtrace.
void check_runtime_failure(const std::string& what, const Run& r, const std::string& names) {
  INFO(report(what, r));
  CHECK_FALSE(r.timed_out);
  CHECK(r.code == 1);
  CHECK(one_line(r.err));
  CHECK_THAT(r.err, Catch::Contains(names));
  CHECK_THAT(r.err, !Catch::Contains("frame #") && !Catch::Contains("Exception raised from"));
}

/// The files in `dir` (names only), hidden ones too.
std::vector<std::string> entries(const fs::path& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

/// Whether the LCM log at `path` holds an EPISODE stop (a complete episode).
bool has_episode_stop(const fs::path& path) {
  lcm::LogFile log(path.string(), "r");
  if (!log.good()) return false;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    if (ev->channel != "EPISODE") continue;
    gap::episode_t m;
    if (m.decode(ev->data, 0, ev->datalen) == ev->datalen && m.event == gap::episode_t::EVENT_STOP) return true;
  }
  return false;
}

}  // namespace

TEST_CASE("an input that is there but corrupt is exit 1 in one line and writes no output", "[tools][cli]") {
  Sandbox box;
  const fs::path in = box.scratch("corrupt");
  // A truncated log: an episode's start without its stop.
  const Run made = box.run({(kBin / "gap-train").string(), "synthetic", "--out", (in / "s.lcmlog").string(), "--episodes",
                            "2", "--min-ticks", "20", "--max-ticks", "30", "--width", "8", "--height", "8"});
  REQUIRE(made.code == 0);
  {
    const std::string whole = gap::testing::read_file((in / "s.lcmlog").string());
    REQUIRE(whole.size() > 20000);
    std::ofstream((in / "truncated.lcmlog").string(), std::ios::binary) << whole.substr(0, 5000);
  }
  const Run ds = box.run({(kBin / "gap-train").string(), "dataset", "--logs", (in / "truncated.lcmlog").string(), "--out",
                          "{dir}/ds", "--width", "8", "--height", "8"});
  check_runtime_failure("gap-train dataset --logs truncated.lcmlog", ds, "truncated");
  CHECK(ds.left_behind.empty());
  // A dataset whose manifest is garbage.
  fs::create_directories(in / "ds");
  std::ofstream((in / "ds" / "manifest.json").string()) << "{ not json";
  const Run phases = box.run({(kBin / "gap-train").string(), "phases", "--data", (in / "ds").string(), "--rho", "fixed"});
  check_runtime_failure("gap-train phases --data corrupt", phases, "manifest");
  const Run exported = box.run({(kBin / "gap-train").string(), "export", "--format", "npz", "--data", (in / "ds").string(),
                                "--out", "{dir}/ex"});
  check_runtime_failure("gap-train export --data corrupt", exported, "manifest");
  CHECK(exported.left_behind.empty());
  CHECK(entries(in / "ds") == std::vector<std::string>{"manifest.json"});  // nothing added beside it
  // A checkpoint file that is not one.
  std::ofstream((in / "bad.ckpt").string()) << "not a checkpoint";
  const Run infer = box.run({(kBin / "gap-infer").string(), "--checkpoint", (in / "bad.ckpt").string()});
  check_runtime_failure("gap-infer --checkpoint bad.ckpt", infer, "bad.ckpt");
  const Run eval = box.run({(kBin / "gap-eval").string(), "--policy", (in / "bad.ckpt").string(), "--episodes", "1",
                            "--out", "{dir}/eval"});
  check_runtime_failure("gap-eval --policy bad.ckpt", eval, "bad.ckpt");
  CHECK(eval.left_behind.empty());
}

// No partial outputs (docs/DEVELOPING.md, "Command-line contract"): a run that fails midway
// leaves no file at a final name that looks complete, and removes its temporaries.
TEST_CASE("gap-collect and gap-eval failing midway leave no summary or results and no temporaries", "[tools][cli]") {
  Sandbox box;
  const fs::path out = box.scratch("collect");
  // A directory where episode 1's log goes: episode 0 completes, episode 1 cannot be kept.
  fs::create_directories(out / "episode_00001.lcmlog" / "blocked");
  // --log-level warn: the progress lines (info) are not the failure's line.
  const Run collect = box.run({(kBin / "gap-collect").string(), "--log-level", "warn", "--episodes", "3", "--no-cameras",
                               "--seed", "1", "--out", out.string()},
                              300.0);
  check_runtime_failure("gap-collect with episode 1's log blocked", collect, "episode_00001.lcmlog");
  CHECK(entries(out) == std::vector<std::string>{"episode_00000.lcmlog", "episode_00001.lcmlog"});  // no summary.json, no .tmp
  CHECK(has_episode_stop(out / "episode_00000.lcmlog"));

  const fs::path rec = box.scratch("record"), eval_out = box.scratch("eval") / "eval";
  fs::create_directories(rec / "expert_id_s0_e1.lcmlog" / "blocked");
  const Run eval = box.run({(kBin / "gap-eval").string(), "--log-level", "warn", "--policy", "expert", "--episodes", "2",
                            "--set", "camera.enabled=false", "--record", rec.string(), "--out", eval_out.string()},
                           300.0);
  check_runtime_failure("gap-eval with rollout 1's log blocked", eval, "expert_id_s0_e1.lcmlog");
  CHECK_FALSE(fs::exists(eval_out / "results.json"));
  CHECK_FALSE(fs::exists(eval_out / "results.md"));
  CHECK(entries(rec) == std::vector<std::string>{"expert_id_s0_e0.lcmlog", "expert_id_s0_e1.lcmlog"});
  CHECK(has_episode_stop(rec / "expert_id_s0_e0.lcmlog"));
}

TEST_CASE("gap-collect killed by SIGTERM leaves only complete episode logs at their final names", "[tools][cli]") {
  Sandbox box;
  const fs::path out = box.scratch("killed");
  gap::ChildSpec spec;
  spec.argv = {(kBin / "gap-collect").string(), "--episodes", "1000", "--no-cameras", "--out", out.string()};
  spec.output = (box.scratch("killed-log") / "output").string();
  spec.own_group = true;
  spec.death_signal = SIGKILL;
  spec.stdin_null = true;
  setenv("LCM_DEFAULT_URL", "memq://", 1);  // in-process only; ChildSpec's empty env is ours
  gap::ChildProcess child(spec);
  // The first episode's log at its final name: the second episode is being written now.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
  while (!fs::exists(out / "episode_00000.lcmlog") && child.poll() < 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  REQUIRE(fs::exists(out / "episode_00000.lcmlog"));
  child.stop(SIGTERM, 30.0);
  INFO("left: " << join(entries(out)) << "\n" << gap::testing::read_file(spec.output));
  CHECK_FALSE(fs::exists(out / "summary.json"));
  int complete = 0;
  for (const auto& name : entries(out)) {
    if (name[0] == '.') continue;  // a temporary (the killed run could not remove it): no final name
    INFO(name);
    CHECK(has_episode_stop(out / name));
    ++complete;
  }
  CHECK(complete >= 1);
}
