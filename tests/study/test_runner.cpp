// gap-study end to end on the real executables at the smallest sizes (tests/study/study-ci.toml):
// a study killed mid-cell resumes without redoing finished cells; one eval cell run twice
// gives the same results; the Slurm scripts run their array tasks; bad input exits 2.
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <thread>

#include "gap/common/child_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin";
const std::string kStudy = kBin + "/gap-study";
const std::string kGrid = std::string(GAP_SOURCE_DIR) + "/tests/study/study-ci.toml";

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("gap-test-study-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

/// Runs argv to its end with its output in `log`; its exit code.
int run(const std::vector<std::string>& argv, const fs::path& log, const std::vector<std::string>& env = {}) {
  gap::ChildProcess c({argv, env, false, SIGKILL, log.string(), -1, true});
  return c.wait();
}

void require_executables() {
  for (const char* exe : {"gap-study", "gap-collect", "gap-train", "gap-train-policy", "gap-eval"})
    if (!fs::exists(kBin + "/" + exe)) FAIL(kBin << "/" << exe << " is not built: build it first (ninja " << exe << ")");
}

/// id -> done.json text of every finished cell under `out`.
std::map<std::string, std::string> finished_cells(const fs::path& out) {
  std::map<std::string, std::string> done;
  for (const auto& e : fs::recursive_directory_iterator(out))
    if (e.path().filename() == "done.json") done[fs::relative(e.path().parent_path(), out).string()] = slurp(e.path());
  return done;
}

/// True while a process's command line mentions `text` (a killed runner's children get
/// SIGKILL from the kernel; this waits until they are gone).
bool process_mentions(const std::string& text) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string cmd = slurp(e.path() / "cmdline");
    for (char& c : cmd)
      if (c == '\0') c = ' ';
    if (cmd.find(text) != std::string::npos && std::stol(name) != getpid()) return true;
  }
  return false;
}

std::string shell_word(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

json rollouts_of(const fs::path& results) { return json::parse(slurp(results)).at("rollouts"); }

}  // namespace

TEST_CASE("runner: a study killed mid-cell resumes without recomputing finished cells") {
  require_executables();
  const fs::path out = fresh_dir("resume");
  const fs::path study = out / "study";
  // Kill the runner while the first eval cell runs (its directory exists, done.json not yet).
  const fs::path first_eval = study / "eval/pick_place/concat/seed0/id";
  {
    gap::ChildProcess runner({{kStudy, "run", kGrid, "--out", study.string()}, {}, false, SIGKILL, (out / "run1.log").string(), -1, true});
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
    while (!fs::exists(first_eval) && runner.poll() < 0 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    INFO(slurp(out / "run1.log"));
    REQUIRE(runner.poll() < 0);  // still running: killed mid-study
    REQUIRE(fs::exists(first_eval));
    runner.signal(SIGKILL);
    runner.wait();
  }
  for (int i = 0; i < 200 && process_mentions(study.string()); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  REQUIRE_FALSE(process_mentions(study.string()));
  const auto before = finished_cells(study);
  REQUIRE(before.count("data/pick_place") == 1);
  REQUIRE(before.count("train/pick_place/concat/seed0") == 1);
  REQUIRE(before.count("train/pick_place/gap/seed0") == 1);
  CHECK(before.count("eval/pick_place/concat/seed0/id") == 0);  // the cell it was killed in
  const auto data_mtime = fs::last_write_time(study / "data/pick_place/done.json");
  const auto ckpt_mtime = fs::last_write_time(study / "train/pick_place/gap/seed0/policy.ckpt");
  // A partial cell left some other way (a failure, a node lost): junk, no done.json.
  fs::create_directories(study / "eval/pick_place/gap/seed0/ood");
  std::ofstream(study / "eval/pick_place/gap/seed0/ood/junk.txt") << "partial";

  const int rc = run({kStudy, "run", kGrid, "--out", study.string(), "-j", "2"}, out / "run2.log");  // resumed 2 at once
  INFO(slurp(out / "run2.log"));
  REQUIRE(rc == 0);
  const auto after = finished_cells(study);
  CHECK(after.size() == 7);
  for (const auto& [id, text] : before) {
    INFO(id);
    CHECK(after.at(id) == text);  // not recomputed: the same done.json
  }
  CHECK(fs::last_write_time(study / "data/pick_place/done.json") == data_mtime);
  CHECK(fs::last_write_time(study / "train/pick_place/gap/seed0/policy.ckpt") == ckpt_mtime);
  CHECK_FALSE(fs::exists(study / "eval/pick_place/gap/seed0/ood/junk.txt"));
  CHECK(slurp(out / "run2.log").find(std::to_string(before.size()) + " finished already") != std::string::npos);

  // The outputs, and the runner's own cost per cell.
  const json s = json::parse(slurp(study / "study.json"));
  CHECK(s["cells_done"] == 7);
  CHECK(s["table"].size() == 4);  // 2 methods x 2 settings
  CHECK(s["comparisons"].size() == 2);
  CHECK(fs::file_size(study / "study.png") > 1000);
  for (const auto& c : s["cells"]) {
    INFO(c["id"]);
    CHECK(c["runner_overhead_s"].get<double>() < 0.05 * c["wall_s"].get<double>());
    CHECK(c["children_cpu_s"].get<double>() > 0.0);
  }
  // A third run does nothing and says so.
  REQUIRE(run({kStudy, "run", kGrid, "--out", study.string()}, out / "run3.log") == 0);
  CHECK(slurp(out / "run3.log").find("7 finished already") != std::string::npos);
  CHECK(finished_cells(study) == after);

  // The grid changed under a finished study: a clear error, exit 2, nothing run.
  const fs::path changed = out / "changed.toml";
  std::string text = slurp(kGrid);
  text.replace(text.find("episodes = 2"), 12, "episodes = 3");
  std::ofstream(changed) << text;
  CHECK(run({kStudy, "run", changed.string(), "--out", study.string()}, out / "run4.log") == 2);
  CHECK(slurp(out / "run4.log").find("other commands") != std::string::npos);
  fs::remove_all(out);
}

TEST_CASE("runner: one eval cell run twice gives the same results.json (cell --id, the array-task path)") {
  require_executables();
  const fs::path out = fresh_dir("determinism");
  const fs::path study = out / "study";
  REQUIRE(run({kStudy, "plan", kGrid, "--out", study.string()}, out / "plan.log") == 0);
  // Out of order first: a cell whose dependency is not finished refuses (exit 1).
  CHECK(run({kStudy, "cell", kGrid, "--out", study.string(), "--id", "train/pick_place/gap/seed0"}, out / "early.log") == 1);
  CHECK(slurp(out / "early.log").find("needs data/pick_place finished first") != std::string::npos);
  for (const char* id : {"data/pick_place", "train/pick_place/gap/seed0", "eval/pick_place/gap/seed0/ood"}) {
    INFO(id << ": " << slurp(out / "cell.log"));
    REQUIRE(run({kStudy, "cell", kGrid, "--out", study.string(), "--id", id}, out / "cell.log") == 0);
  }
  const fs::path cell = study / "eval/pick_place/gap/seed0/ood";
  const json first = rollouts_of(cell / "results.json");
  REQUIRE(first.size() == 1);
  fs::remove_all(cell);
  REQUIRE(run({kStudy, "cell", kGrid, "--out", study.string(), "--index", "6"}, out / "cell2.log") == 0);
  CHECK(rollouts_of(cell / "results.json") == first);
  // Finished: running it again is a no-op that succeeds.
  CHECK(run({kStudy, "cell", kGrid, "--out", study.string(), "--index", "6"}, out / "cell3.log") == 0);
  CHECK(slurp(out / "cell3.log").find("finished already") != std::string::npos);
  fs::remove_all(out);
}

TEST_CASE("runner: the mechanism cells (reliance, probe) of a policy, and gather on a study in progress") {
  require_executables();
  const fs::path out = fresh_dir("analysis");
  const fs::path study = out / "study";
  const std::string grid = std::string(GAP_SOURCE_DIR) + "/tests/study/study-ci-analysis.toml";
  for (const char* id : {"data/pick_place", "train/pick_place/gap/seed0", "analysis/pick_place/gap/seed0/reliance",
                         "analysis/pick_place/gap/seed0/probe"}) {
    INFO(id << ": " << slurp(out / "cell.log"));
    REQUIRE(run({kStudy, "cell", grid, "--out", study.string(), "--id", id}, out / "cell.log") == 0);
  }
  CHECK(fs::exists(study / "analysis/pick_place/gap/seed0/reliance/reliance.json"));
  CHECK(fs::exists(study / "analysis/pick_place/gap/seed0/probe/probe.json"));
  REQUIRE(run({kStudy, "plan", grid, "--out", study.string()}, out / "plan.log") == 0);  // gather reads DIR/grid.toml
  REQUIRE(run({kStudy, "gather", study.string()}, out / "gather.log") == 0);
  const json s = json::parse(slurp(study / "study.json"));
  CHECK(s["cells_total"] == 1 + 2 + 4 + 4);
  CHECK(s["cells_done"] == 4);
  REQUIRE(s["mechanism"].size() == 1);
  const json& m = s["mechanism"][0];
  CHECK(m["method"] == "gap");
  for (const char* k : {"follows_image_all", "probe_zv_val_mse", "probe_zs_val_mse", "mean_baseline_val_mse", "policy_val_mse"}) {
    INFO(k << ": " << m.dump());
    REQUIRE(m.contains(k));
    CHECK(m[k]["mean"].is_number());
  }
  CHECK(slurp(study / "study.md").find("## Mechanism") != std::string::npos);
  fs::remove_all(out);
}

TEST_CASE("runner: the Slurm scripts are valid bash and their array tasks run the study") {
  require_executables();
  const fs::path out = fresh_dir("slurm");
  const fs::path study = out / "study";
  REQUIRE(run({kStudy, "sbatch", kGrid, "--out", study.string(), "--partition", "cpu", "--time", "00:30:00",
               "--max-parallel", "4", "--sbatch-option=--mem=4G"},
              out / "sbatch.log") == 0);
  const fs::path slurm = study / "slurm";
  for (const char* f : {"data.sbatch", "train.sbatch", "eval.sbatch", "gather.sbatch", "submit.sh"}) {
    INFO(f);
    CHECK(run({"bash", "-n", (slurm / f).string()}, out / "bash-n.log") == 0);
  }
  const std::string train = slurp(slurm / "train.sbatch");
  CHECK(train.find("#SBATCH --array=0-1%4\n") != std::string::npos);  // 2 train cells
  CHECK(train.find("#SBATCH --partition=cpu\n") != std::string::npos);
  CHECK(train.find("#SBATCH --time=00:30:00\n") != std::string::npos);
  CHECK(train.find("#SBATCH --mem=4G\n") != std::string::npos);
  CHECK(train.find("--index $((1 + SLURM_ARRAY_TASK_ID))") != std::string::npos);  // data is index 0
  CHECK(slurp(slurm / "eval.sbatch").find("#SBATCH --array=0-3%4\n") != std::string::npos);
  // A stand-in sbatch: runs each array task at once with SLURM_ARRAY_TASK_ID set, records
  // its dependency flag, prints a job id. submit.sh then runs the whole study in stage order.
  const fs::path fake = out / "sbatch";
  std::ofstream(fake) << "#!/bin/bash\nset -e\nfor a; do case $a in --dependency=*) echo \"$a\" >> " << (out / "deps.txt").string()
                      << ";; --*) ;; *) script=$a;; esac; done\n"
                         "range=$(sed -n 's/^#SBATCH --array=\\([0-9]*-[0-9]*\\).*/\\1/p' \"$script\")\n"
                         "if [[ -n $range ]]; then for i in $(seq ${range%-*} ${range#*-}); do SLURM_ARRAY_TASK_ID=$i bash \"$script\"; done\n"
                         "else bash \"$script\"; fi > /dev/null\n"
                         "echo $((1000 + $(wc -l < " << (out / "deps.txt").string() << " 2>/dev/null || echo 0)))\n";
  fs::permissions(fake, fs::perms::owner_all);
  std::vector<std::string> env;
  for (char** e = environ; *e != nullptr; ++e) env.emplace_back(*e);
  env.push_back("SBATCH=" + fake.string());
  const int rc = run({"bash", (slurm / "submit.sh").string()}, out / "submit.log", env);
  INFO(slurp(out / "submit.log"));
  REQUIRE(rc == 0);
  CHECK(slurp(out / "deps.txt") == "--dependency=afterok:1000\n--dependency=afterok:1001\n--dependency=afterok:1002\n");
  CHECK(finished_cells(study).size() == 7);
  CHECK(fs::exists(study / "study.json"));  // the gather job
  // An array task without SLURM_ARRAY_TASK_ID refuses clearly.
  std::vector<std::string> bare;
  for (char** e = environ; *e != nullptr; ++e)
    if (std::string(*e).rfind("SLURM_ARRAY_TASK_ID=", 0) != 0) bare.emplace_back(*e);
  CHECK(run({"bash", (slurm / "eval.sbatch").string()}, out / "bare.log", bare) != 0);
  CHECK(slurp(out / "bare.log").find("SLURM_ARRAY_TASK_ID") != std::string::npos);
  fs::remove_all(out);
}

TEST_CASE("runner: bad grids and bad cell indices exit 2 with the file and the key") {
  const fs::path out = fresh_dir("bad");
  std::ofstream(out / "bad.toml") << "[study]\ntasks = [\"pick_place\"]\nmethods = [\"gap\"]\ntrain_seeds = [0]\n[train]\nepochs = -1\n";
  CHECK(run({kStudy, "run", (out / "bad.toml").string(), "--out", (out / "s").string()}, out / "bad.log") == 2);
  const std::string msg = slurp(out / "bad.log");
  CHECK(msg.find("bad.toml") != std::string::npos);
  CHECK(msg.find("train.epochs") != std::string::npos);
  CHECK_FALSE(fs::exists(out / "s"));  // nothing made before the grid was checked
  CHECK(run({kStudy, "plan", (out / "missing.toml").string(), "--out", (out / "s").string()}, out / "missing.log") == 2);
  CHECK(run({kStudy, "cell", kGrid, "--out", (out / "s").string(), "--index", "99"}, out / "index.log") == 2);
  CHECK(slurp(out / "index.log").find("not a cell") != std::string::npos);
  CHECK(run({kStudy, "cell", kGrid, "--out", (out / "s").string(), "--id", "train/nope"}, out / "id.log") == 2);
  CHECK(run({kStudy, "--help"}, out / "help.log") == 0);
  CHECK(slurp(out / "help.log").find("gather") != std::string::npos);
  fs::remove_all(out);
}

namespace {

/// The first of `names` found in PATH, /usr/sbin or /usr/bin; "" if none.
std::string find_program(const std::string& name) {
  std::string path = getenv("PATH") ? getenv("PATH") : "";
  path += ":/usr/sbin:/usr/bin:/sbin";
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':'))
    if (!dir.empty() && access((dir + "/" + name).c_str(), X_OK) == 0) return dir + "/" + name;
  return "";
}

std::string output_of(const std::vector<std::string>& argv, const std::vector<std::string>& env, const fs::path& tmp) {
  run(argv, tmp, env);
  return slurp(tmp);
}

}  // namespace

TEST_CASE("runner: a live single-node Slurm started by the test runs the study's arrays") {
  // munged, slurmctld and slurmd as this test's own processes: a private munge socket and
  // key, a private slurm.conf (SLURM_CONF), ports, state and spool directories. Nothing of
  // the system's (/etc/munge, /etc/slurm, systemd) is used or changed.
  std::map<std::string, std::string> prog;
  for (const char* p : {"munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"}) prog[p] = find_program(p);
  for (const auto& [name, path] : prog)
    if (path.empty()) {
      WARN(name << " not installed (Debian: apt-get install slurm-wlm munge): the live Slurm test did not run");
      return;
    }
  require_executables();
  const fs::path out = fresh_dir("live-slurm");
  const fs::path d = out / "slurm";
  for (const char* sub : {"state", "spool", "log"}) fs::create_directories(d / sub);
  {
    std::ofstream key(d / "munge.key", std::ios::binary);
    std::ifstream rnd("/dev/urandom", std::ios::binary);
    std::vector<char> buf(1024);
    rnd.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    key.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }
  fs::permissions(d / "munge.key", fs::perms::owner_read | fs::perms::owner_write);
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  std::string node(host);
  node = node.substr(0, node.find('.'));
  const char* user_env = getenv("USER");
  const std::string user = getuid() == 0 ? "root" : (user_env ? user_env : "nobody");
  const int port = 20000 + static_cast<int>(getpid() % 10000) * 2;
  const unsigned cpus = std::max(1u, std::thread::hardware_concurrency());
  const std::string conf = (d / "slurm.conf").string();
  std::ofstream(conf) << "ClusterName=gaptest\nSlurmctldHost=" << node << "(127.0.0.1)\nSlurmUser=" << user
                      << "\nSlurmdUser=" << user << "\nAuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket="
                      << (d / "munge.sock").string() << "\nSlurmctldPort=" << port << "\nSlurmdPort=" << port + 1
                      << "\nStateSaveLocation=" << (d / "state").string() << "\nSlurmdSpoolDir=" << (d / "spool").string()
                      << "\nSlurmctldPidFile=" << (d / "slurmctld.pid").string() << "\nSlurmdPidFile=" << (d / "slurmd.pid").string()
                      << "\nSlurmctldLogFile=" << (d / "log/slurmctld.log").string()
                      << "\nSlurmdLogFile=" << (d / "log/slurmd.log").string()
                      << "\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n"
                         "AccountingStorageType=accounting_storage/none\nMpiDefault=none\nSwitchType=switch/none\n"
                         "SchedulerType=sched/builtin\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n"
                         "ReturnToService=2\nNodeName="
                      << node << " NodeAddr=127.0.0.1 CPUs=" << cpus
                      << " State=UNKNOWN\nPartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n";
  std::vector<std::string> env;
  for (char** e = environ; *e != nullptr; ++e)
    if (std::string(*e).rfind("SLURM_", 0) != 0) env.emplace_back(*e);
  env.push_back("SLURM_CONF=" + conf);
  auto daemon = [&](const std::vector<std::string>& argv, const char* log) {
    return std::make_unique<gap::ChildProcess>(gap::ChildSpec{argv, env, true, SIGKILL, (d / log).string(), -1, true});
  };
  auto munged = daemon({prog["munged"], "-F", "-f", "--socket=" + (d / "munge.sock").string(), "--key-file=" + (d / "munge.key").string(),
                        "--pid-file=" + (d / "munged.pid").string(), "--log-file=" + (d / "munged.log").string(),
                        "--seed-file=" + (d / "munged.seed").string()},
                       "munged.out");
  for (int i = 0; i < 100 && !fs::exists(d / "munge.sock"); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  auto ctld = daemon({prog["slurmctld"], "-D", "-f", conf}, "slurmctld.out");
  std::this_thread::sleep_for(std::chrono::seconds(1));
  auto slurmd = daemon({prog["slurmd"], "-D", "-f", conf, "-N", node}, "slurmd.out");
  std::string state;
  for (int i = 0; i < 60; ++i) {
    state = output_of({prog["sinfo"], "-h", "-o", "%t"}, env, out / "sinfo.txt");
    if (state.rfind("idle", 0) == 0) break;
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  if (state.rfind("idle", 0) != 0) {
    const std::string why = slurp(d / "log/slurmctld.log") + slurp(d / "log/slurmd.log") + slurp(d / "slurmd.out");
    if (getuid() != 0) {
      WARN("single-node Slurm did not come up as a non-root user (sinfo: " << state << "); logs:\n" << why);
      return;
    }
    FAIL("single-node Slurm did not come up (sinfo: " << state << "); logs:\n" << why);
  }
  const fs::path study = out / "study";
  REQUIRE(run({kStudy, "sbatch", kGrid, "--out", study.string(), "--cpus-per-task", "1", "--submit"}, out / "submit.log", env) == 0);
  INFO(slurp(out / "submit.log"));
  bool finished = false;
  for (int i = 0; i < 600 && !finished; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    finished = fs::exists(study / "study.json") &&
               output_of({prog["squeue"], "-h", "-o", "%i"}, env, out / "squeue.txt").find_first_not_of(" \n") == std::string::npos;
  }
  INFO("squeue: " << output_of({prog["squeue"]}, env, out / "squeue.txt") << "\nslurmctld.log:\n" << slurp(d / "log/slurmctld.log"));
  REQUIRE(finished);
  CHECK(finished_cells(study).size() == 7);
  size_t task_logs = 0;
  for (const auto& e : fs::directory_iterator(study / "slurm/logs")) task_logs += e.path().extension() == ".out";
  CHECK(task_logs == 1 + 2 + 4 + 1);  // every array task and the gather job wrote its log
  const json s = json::parse(slurp(study / "study.json"));
  CHECK(s["cells_done"] == 7);
  slurmd.reset();
  ctld.reset();
  munged.reset();
  fs::remove_all(out);
}

TEST_CASE("runner: GNU parallel runs a study stage by stage through its ssh-login path (-S 2/:, the local machine)") {
  const std::string parallel = find_program("parallel");
  if (parallel.empty()) {
    WARN("GNU parallel not installed (apt-get install parallel): the test did not run");
    return;
  }
  require_executables();
  const fs::path out = fresh_dir("parallel");
  const fs::path study = out / "study";
  // What docs/study.md tells a user to type, with ':' (this machine) for the host list.
  std::ostringstream script;
  script << "set -euo pipefail\nS=" << shell_word(kStudy) << " G=" << shell_word(kGrid) << " O=" << shell_word(study.string()) << "\n"
         << "$S plan \"$G\" --out \"$O\" > /dev/null\n"
         << "for stage in data train eval; do\n"
         << "  " << parallel << " --will-cite -S 2/: --halt now,fail=1 \"$S\" cell \"$G\" --out \"$O\" --index {} ::: "
         << "$($S plan \"$G\" --out \"$O\" --stage $stage --indices --pending)\n"
         << "done\n$S gather \"$O\" > /dev/null\n";
  const int rc = run({"bash", "-c", script.str()}, out / "parallel.log");
  INFO(slurp(out / "parallel.log"));
  REQUIRE(rc == 0);
  CHECK(finished_cells(study).size() == 7);
  CHECK(fs::exists(study / "study.json"));
  CHECK(slurp(out / "parallel.log").find("finished in") != std::string::npos);
  fs::remove_all(out);
}
