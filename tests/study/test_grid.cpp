// Grid files: what a good one gives (cells, command lines, defaults) and what a bad one says.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "gap/common/config.hpp"
#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"
#include "gap/study/slurm.hpp"

using namespace gap::study;

namespace {
const char* kGood = R"(
[study]
name = "t"
tasks = ["pick_place", "assembly"]
methods = ["vision", "concat", {name = "gap-eq5", method = "gap", args = ["--gap-formula", "eq5"]}, "gap"]
train_seeds = [0, 1]
[[setting]]
placement = "id"
[[setting]]
name = "ood-light"
placement = "ood"
perturbation = "lighting"
[collect]
episodes = 3
[train]
epochs = 2
threads = 1
args = ["--max-steps-per-epoch", "4"]
[eval]
rollouts = 2
)";

std::string error_of(const std::string& text) {
  try {
    parse_grid(text, "grid.toml");
  } catch (const gap::ConfigError& e) {
    return e.what();
  }
  return "";
}

bool contains(const std::vector<std::string>& v, const std::string& s) { return std::find(v.begin(), v.end(), s) != v.end(); }
}  // namespace

TEST_CASE("grid: a good grid, its defaults and its cells") {
  const Grid g = parse_grid(kGood, "grid.toml");
  CHECK(g.name == "t");
  REQUIRE(g.methods.size() == 4);
  CHECK(g.methods[2].name == "gap-eq5");
  CHECK(g.methods[2].method == "gap");
  CHECK(g.settings[0].name == "id");
  CHECK(g.settings[1].perturbation == "lighting");
  CHECK(g.collect.seed == 1);
  CHECK(g.eval.seed_base == 100000);
  REQUIRE(g.stats.comparisons.size() == 2);  // default: gap - concat, gap - vision
  CHECK(g.stats.comparisons[0] == std::make_pair(std::string("gap"), std::string("concat")));

  const auto cells = plan_cells(g);
  REQUIRE(cells.size() == 2 + 2 * 4 * 2 + 2 * 4 * 2 * 2);
  for (size_t i = 0; i < cells.size(); ++i) {
    CHECK(cells[i].index == i);
    for (size_t d : cells[i].deps) CHECK(d < i);  // stage order: dependencies come first
  }
  CHECK(cells[0].id == "data/pick_place");
  CHECK(cells[2].id == "train/pick_place/vision/seed0");
  CHECK(cells[2].deps == std::vector<size_t>{0});
  const long ev = find_cell(cells, "eval/assembly/gap-eq5/seed1/ood-light");
  REQUIRE(ev >= 0);
  CHECK(cells[cells[static_cast<size_t>(ev)].deps[0]].id == "train/assembly/gap-eq5/seed1");

  const auto train = cell_commands(g, cells[static_cast<size_t>(find_cell(cells, "train/assembly/gap-eq5/seed1"))], "/s", "/b");
  REQUIRE(train.size() == 1);
  const auto& argv = train[0].argv;
  CHECK(argv[0] == "/b/gap-train");
  CHECK(contains(argv, "/s/data/assembly/dataset/phase_model.bin"));
  CHECK(contains(argv, "eq5"));
  CHECK(*(std::find(argv.begin(), argv.end(), "--seed") + 1) == "1");
  CHECK(*(std::find(argv.begin(), argv.end(), "--threads") + 1) == "1");
  const auto eval = cell_commands(g, cells[static_cast<size_t>(ev)], "/s", "/b");
  CHECK(contains(eval[0].argv, "--perturb"));
  CHECK(contains(eval[0].argv, "/s/train/assembly/gap-eq5/seed1/policy.ckpt"));
  const auto data = cell_commands(g, cells[0], "/s", "/b");
  REQUIRE(data.size() == 3);
  CHECK(data[0].name == "collect");
  // The signature does not depend on where the study or the build lives.
  CHECK(cell_signature(data, "/s", "/b") == cell_signature(cell_commands(g, cells[0], "/elsewhere/x", "/bin2"), "/elsewhere/x", "/bin2"));
  CHECK(cell_signature(data, "/s", "/b")[0][0] == "$BIN/gap-collect");
}

TEST_CASE("grid: analysis cells, and the Slurm scripts with and without them") {
  const std::string base = "[study]\nname = \"a\"\ntasks = [\"pick_place\"]\nmethods = [\"concat\", \"gap\"]\ntrain_seeds = [0, 1]\n";
  const Grid g = parse_grid(base + "[analysis]\nreliance = true\nprobe = true\nprobe_args = [\"--epochs\", \"5\"]\n", "grid.toml");
  const auto cells = plan_cells(g);
  REQUIRE(cells.size() == 1 + 4 + 8 + 8);
  const long probe = find_cell(cells, "analysis/pick_place/gap/seed1/probe");
  REQUIRE(probe >= 0);
  const Cell& c = cells[static_cast<size_t>(probe)];
  CHECK(c.stage == Stage::kAnalysis);
  CHECK(cells[c.deps[0]].id == "train/pick_place/gap/seed1");
  CHECK(cell_product(c) == "probe.json");
  const auto cmd = cell_commands(g, c, "/s", "/b");
  CHECK(cmd[0].argv == std::vector<std::string>{"/b/gap-eval", "probe", "--policy", "/s/train/pick_place/gap/seed1/policy.ckpt",
                                                "--data", "/s/data/pick_place/dataset", "--out",
                                                "/s/analysis/pick_place/gap/seed1/probe", "--epochs", "5"});
  CHECK_THAT(error_of(base + "[analysis]\nreliance = 1"), Catch::Matchers::Contains("analysis.reliance"));

  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("gap-test-study-sbatch-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  for (bool with : {true, false}) {
    std::ofstream(dir / "grid.toml") << base << (with ? "[analysis]\nreliance = true\n" : "");
    const Grid gg = load_grid((dir / "grid.toml").string());
    RunOptions o;
    o.out_dir = (dir / (with ? "with" : "without")).string();
    o.bin_dir = "/b";
    SbatchOptions so;
    so.gap_study = "/b/gap-study";
    const SbatchFiles f = write_sbatch(gg, plan_cells(gg), o, so);
    CHECK(f.scripts.size() == (with ? 5u : 4u));
    std::ifstream in(f.submit);
    std::stringstream text;
    text << in.rdbuf();
    INFO(text.str());
    CHECK((text.str().find("--dependency=afterok:$train analysis.sbatch") != std::string::npos) == with);
    CHECK((text.str().find("--dependency=afterok:$eval:$analysis gather.sbatch") != std::string::npos) == with);
    CHECK((text.str().find("--dependency=afterok:$eval gather.sbatch") != std::string::npos) == !with);
    if (with) {
      std::ifstream a(o.out_dir + "/slurm/analysis.sbatch");
      std::stringstream at;
      at << a.rdbuf();
      CHECK(at.str().find("--index $((13 + SLURM_ARRAY_TASK_ID))") != std::string::npos);  // 1 data + 4 train + 8 eval
      CHECK(at.str().find("#SBATCH --array=0-3\n") != std::string::npos);
    }
  }
  fs::remove_all(dir);
}

TEST_CASE("grid: the example grids parse") {
  for (const char* f : {"/config/study.toml", "/tests/study/study-ci.toml", "/tests/study/study-ci-analysis.toml"}) {
    INFO(f);
    const Grid g = load_grid(std::string(GAP_SOURCE_DIR) + f);
    CHECK(!plan_cells(g).empty());
  }
}

TEST_CASE("grid: a bad grid names the file, the key and what is wrong") {
  using Catch::Matchers::Contains;
  CHECK_THAT(error_of("[study\n"), Contains("grid.toml") && Contains("not valid TOML: line 1"));
  CHECK_THAT(error_of("x = 1"), Contains("key 'x'") && Contains("unknown key"));
  CHECK_THAT(error_of("[collect]\nepisodes = 3"), Contains("key 'study'") && Contains("missing"));
  const std::string base = "[study]\ntasks = [\"pick_place\"]\nmethods = [\"gap\"]\ntrain_seeds = [0]\n";
  CHECK(error_of(base).empty());
  CHECK_THAT(error_of(base + "[train]\nepocs = 3"), Contains("key 'train.epocs'") && Contains("unknown key"));
  CHECK_THAT(error_of(base + "[train]\nepochs = \"3\""), Contains("key 'train.epochs'") && Contains("wrong type"));
  CHECK_THAT(error_of(base + "[train]\nepochs = 0"), Contains("key 'train.epochs'") && Contains("out of range"));
  CHECK_THAT(error_of(base + "[eval]\nargs = [1]"), Contains("key 'eval.args'") && Contains("not a string"));
  CHECK_THAT(error_of(base + "[[setting]]\nplacement = \"far\""), Contains("setting[0].placement") && Contains("not one of"));
  CHECK_THAT(error_of(base + "[[setting]]\nperturbation = \"fog\""), Contains("setting[0].perturbation"));
  CHECK_THAT(error_of(base + "[[setting]]\nplacement = \"id\"\n[[setting]]\nname = \"id\""), Contains("appears twice"));
  CHECK_THAT(error_of(base + "[stats]\ncomparisons = [[\"gap\", \"concat\"]]"), Contains("stats.comparisons[0]") && Contains("not a name"));
  CHECK_THAT(error_of(base + "[stats]\ncomparisons = [\"gap\"]"), Contains("stats.comparisons[0]"));
  CHECK_THAT(error_of("[study]\ntasks = [\"pick_place\"]\nmethods = [\"gapp\"]\ntrain_seeds = [0]"),
             Contains("study.methods[0]") && Contains("not one of"));
  CHECK_THAT(error_of("[study]\ntasks = [\"../x\"]\nmethods = [\"gap\"]\ntrain_seeds = [0]"), Contains("study.tasks"));
  CHECK_THAT(error_of("[study]\ntasks = [\"a\"]\nmethods = [\"gap\"]\ntrain_seeds = [0, 0]"), Contains("appears twice"));
  CHECK_THAT(error_of("[study]\ntasks = [\"a\"]\nmethods = [\"gap\"]\ntrain_seeds = [-1]"), Contains("study.train_seeds"));
  CHECK_THAT(error_of("[study]\ntasks = [\"a\"]\nmethods = [{name = \"x\"}]\ntrain_seeds = [0]"),
             Contains("study.methods[0].method") && Contains("missing"));
  CHECK_THAT(error_of(base + "[collect]\nseed = 99990\nepisodes = 20"), Contains("eval.seed_base") && Contains("overlap"));
  CHECK_THAT(error_of(base + "[eval]\nseeds = 2\nrollouts = 1001"), Contains("eval.rollouts"));
  CHECK_THROWS_AS(load_grid("/nonexistent/grid.toml"), gap::ConfigError);
}

TEST_CASE("grid: run order by training seed: data first, then each seed's cells of every method and stage") {
  const std::string base = "[study]\nname = \"o\"\ntasks = [\"pick_place\"]\nmethods = [\"concat\", \"gap\"]\ntrain_seeds = [0, 1, 2]\n";
  const Grid g = parse_grid(base + "[analysis]\nreliance = true\n", "grid.toml");
  const auto cells = plan_cells(g);
  const auto plan = run_order(cells, RunOrder::kPlan);
  for (size_t i = 0; i < plan.size(); ++i) CHECK(plan[i] == i);
  const auto seed = run_order(cells, RunOrder::kSeed);
  REQUIRE(seed.size() == cells.size());
  CHECK(cells[seed[0]].stage == Stage::kData);
  std::vector<bool> seen(cells.size(), false);
  int64_t last_seed = -1;
  for (size_t i : seed) {
    const Cell& c = cells[i];
    CHECK(c.train_seed >= last_seed);  // never back to an earlier seed
    last_seed = c.train_seed;
    for (size_t d : c.deps) CHECK(seen[d]);  // dependencies still come first
    seen[i] = true;
  }
  CHECK(std::find(seen.begin(), seen.end(), false) == seen.end());
  // Seed 0: 2 trainings, 4 evaluations (the default settings id and ood), 2 reliance cells, before seed 1's first.
  size_t first_seed1 = 0;
  while (cells[seed[first_seed1]].train_seed < 1) ++first_seed1;
  CHECK(first_seed1 == 1 + 2 + 4 + 2);
  CHECK(parse_run_order("seed") == RunOrder::kSeed);
  CHECK_THROWS_AS(parse_run_order("random"), gap::ConfigError);
}
