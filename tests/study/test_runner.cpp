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

  const int rc = run({kStudy, "run", kGrid, "--out", study.string()}, out / "run2.log");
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
