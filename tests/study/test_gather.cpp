// gather on a study directory written by hand: known successes give known tables, pairs
// and intervals (no executables needed).
#include <catch2/catch.hpp>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

#include "gap/study/gather.hpp"
#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"
#include "gap/study/stats.hpp"

using namespace gap::study;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {
const char* kGrid = R"(
[study]
name = "hand"
tasks = ["pick_place"]
methods = ["concat", "gap"]
train_seeds = [0, 1]
[[setting]]
placement = "ood"
[eval]
rollouts = 10
[stats]
bootstrap_samples = 2000
)";

/// results.json as gap-eval writes it: `successes` of 10 rollouts (episodes 0..9) succeed.
void write_results(const fs::path& dir, const std::vector<int>& successes, const std::string& task = "pick_place") {
  json j;
  j["rollouts"] = json::array();
  for (int e = 0; e < 10; ++e)
    j["rollouts"].push_back({{"policy", "policy"}, {"task", task}, {"placement", "ood"}, {"perturbation", ""},
                             {"seed", 0}, {"episode", e}, {"placement_seed", 100000 + e},
                             {"success", std::find(successes.begin(), successes.end(), e) != successes.end()},
                             {"steps", 10}, {"duration_s", 1.0}});
  j["summary"] = json::array();
  std::ofstream(dir / "results.json") << j.dump(2);
}

void write_done(const fs::path& dir, double wall, double overhead) {
  fs::create_directories(dir);
  std::ofstream(dir / "done.json") << json({{"wall_s", wall}, {"runner_overhead_s", overhead}, {"children_cpu_s", wall}}).dump();
}

/// kGrid with `from` replaced by `to` (empty: as it is), plus `extra` at the end (in [stats]).
std::string grid_with(const std::string& from, const std::string& to, const std::string& extra = "") {
  std::string grid = kGrid;
  if (!from.empty()) grid.replace(grid.find(from), from.size(), to);
  return grid + extra;
}

/// A fresh study directory holding `grid` as its grid.toml; returns it and the loaded grid.
std::pair<fs::path, Grid> fresh_study(const std::string& name, const std::string& grid) {
  const fs::path out = fs::temp_directory_path() / ("gap-test-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(out);
  fs::create_directories(out);
  std::ofstream(out / "grid.toml") << grid;
  return {out, load_grid((out / "grid.toml").string())};
}
}  // namespace

TEST_CASE("gather: known successes give the table, the pairs, the intervals and the cost") {
  const auto [out, g] = fresh_study("gather", kGrid);
  for (const auto& c : plan_cells(g)) {
    const fs::path dir = cell_dir(out.string(), c);
    write_done(dir, 10.0, 0.01);
    if (c.stage == Stage::kTrain) {
      // 4 epochs, GAP on for the first half: only epochs 0 and 1 count; -1 is "no value".
      std::ofstream j(dir / "policy.ckpt.jsonl");
      j << json({{"type", "header"}, {"options", {{"epochs", 4}, {"gap", {{"active_fraction", 0.5}}}}}}).dump() << "\n";
      const double hi[] = {0.02, 0.04, 9.0, 9.0}, lo[] = {0.01, 0.01, 9.0, -1};
      for (int e = 0; e < 4; ++e)
        j << json({{"epoch", e}, {"val_loss", 0.5 - 0.1 * e}, {"adam_proprio_hi", hi[e]}, {"adam_proprio_lo", lo[e]},
                   {"grad_proprio_hi", -1.0}, {"grad_proprio_lo", 0.2}}).dump() << "\n";
      j << "{cut short by a kill\n";
    }
    if (c.stage != Stage::kEval) continue;
    // concat: seed 0 succeeds on episodes 0-4, seed 1 on 0-5; gap: 0-7 and 0-8.
    const int n = (c.method == "concat" ? 5 : 8) + static_cast<int>(c.train_seed);
    std::vector<int> s;
    for (int e = 0; e < n; ++e) s.push_back(e);
    write_results(dir, s);
  }
  // A cell in progress (no done.json) is listed, not counted.
  fs::create_directories(out / "eval/extra");
  const GatherSummary sum = gather(out.string());
  CHECK(sum.cells == 1 + 4 + 4);
  CHECK(sum.cells_done == 9);
  CHECK(fs::exists(sum.plot_png));
  std::ifstream in(sum.study_json);
  const json j = json::parse(in);
  REQUIRE(j["table"].size() == 2);
  const json& concat = j["table"][0];
  CHECK(concat["method"] == "concat");
  CHECK(concat["mean_percent"].get<double>() == Approx(55.0));
  CHECK(concat["std_percent"].get<double>() == Approx(7.0710678118654755));
  CHECK(concat["successes"] == 11);
  CHECK(concat["rollouts"] == 20);
  const Interval w = wilson_interval(11, 20);
  CHECK(concat["wilson95_percent"][0].get<double>() == Approx(100 * w.low));
  REQUIRE(j["comparisons"].size() == 1);  // gap - concat; no vision in this grid
  const json& cmp = j["comparisons"][0];
  CHECK(cmp["a"] == "gap");
  CHECK(cmp["pairs"] == 20);
  CHECK(cmp["train_seeds"] == 2);
  CHECK(cmp["difference_points"].get<double>() == Approx(30.0));  // 17/20 - 11/20
  CHECK(cmp["ci95_points"][0].get<double>() <= 30.0);
  CHECK(cmp["ci95_points"][1].get<double>() >= 30.0);
  CHECK(cmp["ci95_points"][0].get<double>() > 0.0);  // every pair has gap >= concat
  CHECK(cmp["rollouts_needed_per_method"] == rollouts_to_detect(0.85, 0.55));
  // One comparison: the family's interval is the 95% one.
  CHECK(cmp["ci_family_level"].get<double>() == Approx(0.95));
  CHECK(cmp["ci_family_points"] == cmp["ci95_points"]);
  REQUIRE(j["training"].size() == 2);
  const json& tr = j["training"][1];
  CHECK(tr["method"] == "gap");
  CHECK(tr["val_loss"]["mean"].get<double>() == Approx(0.2));
  CHECK(tr["adam_proprio_hi"]["mean"].get<double>() == Approx(0.03));
  CHECK(tr["adam_proprio_lo"]["mean"].get<double>() == Approx(0.01));
  CHECK(tr["adam_proprio_hi_over_lo"]["mean"].get<double>() == Approx(3.0));
  CHECK(tr["grad_proprio_hi"]["per_seed"].empty());  // -1 everywhere: no value, not -1
  CHECK(tr["wall_s"]["mean"].get<double>() == Approx(10.0));
  CHECK(j["compute"]["eval"]["cells"] == 4);
  CHECK(j["compute"]["eval"]["runner_overhead_max_fraction"].get<double>() == Approx(0.001));
  CHECK(sum.markdown.find("| gap | 85.0 +- 7.1 (n=2)") != std::string::npos);
  CHECK(sum.markdown.find("| pick_place | ood | gap - concat | +30.0 |") != std::string::npos);
  // The same directory gives the same files (bootstrap seed fixed).
  std::ifstream in2(gather(out.string()).study_json);
  CHECK(json::parse(in2) == j);
  fs::remove_all(out);
}

TEST_CASE("gather: several tasks give each task's difference and the tasks pooled, each kept as a stratum") {
  const auto [out, g] =
      fresh_study("gather-tasks", grid_with("tasks = [\"pick_place\"]", "tasks = [\"pick_place\", \"assembly\"]"));
  REQUIRE(g.tasks.size() == 2);
  for (const auto& c : plan_cells(g)) {
    const fs::path dir = cell_dir(out.string(), c);
    write_done(dir, 10.0, 0.01);
    if (c.stage != Stage::kEval) continue;
    // pick_place: gap succeeds on 0-7, concat on 0-3 (+4 of 10 per seed); assembly: both on 0-4.
    const int n = c.task == "assembly" ? 5 : (c.method == "gap" ? 8 : 4);
    std::vector<int> s;
    for (int e = 0; e < n; ++e) s.push_back(e);
    write_results(dir, s, c.task);
  }
  const GatherSummary sum = gather(out.string());
  std::ifstream in(sum.study_json);
  const json j = json::parse(in);
  REQUIRE(j["comparisons"].size() == 3);  // each task, then both pooled
  CHECK(j["comparisons"][0]["task"] == "pick_place");
  CHECK(j["comparisons"][0]["difference_points"].get<double>() == Approx(40.0));
  CHECK(j["comparisons"][1]["task"] == "assembly");
  CHECK(j["comparisons"][1]["difference_points"].get<double>() == Approx(0.0));
  const json& all = j["comparisons"][2];
  CHECK(all["task"] == "all 2 tasks");
  CHECK(all["tasks_pooled"] == 2);
  CHECK(all["pairs"] == 40);
  CHECK(all["train_seeds"] == 4);
  CHECK(all["difference_points"].get<double>() == Approx(20.0));
  CHECK(all["a_percent"].get<double>() == Approx(65.0));  // (16 + 10) / 40
  // Within each task the seeds agree and assembly's pairs are all ties: the interval holds 20 and not 0.
  CHECK(all["ci95_points"][0].get<double>() < 20.0);
  CHECK(all["ci95_points"][1].get<double>() > 20.0);
  CHECK(all["ci95_points"][0].get<double>() > 0.0);
  CHECK(sum.markdown.find("| all 2 tasks | ood | gap - concat | +20.0 |") != std::string::npos);
  CHECK(sum.markdown.find("95.00% CI (family)") != std::string::npos);
  fs::remove_all(out);
}

TEST_CASE("gather: several comparisons give a Bonferroni interval at 1 - 0.05 / k, wider than the 95% one") {
  const auto [out, g] = fresh_study(
      "gather-family",
      grid_with("methods = [\"concat\", \"gap\"]", "methods = [\"concat\", \"gap\", {name = \"gap-b\", method = \"gap\"}]",
                "comparisons = [[\"gap\", \"concat\"], [\"gap-b\", \"concat\"], [\"gap-b\", \"gap\"], [\"concat\", \"gap\"]]\n"));
  for (const auto& c : plan_cells(g)) {
    const fs::path dir = cell_dir(out.string(), c);
    write_done(dir, 10.0, 0.01);
    if (c.stage != Stage::kEval) continue;
    // concat succeeds on episodes 0-4 and 9, gap and gap-b on 0-7: a difference with ties and one loss.
    std::vector<int> s = {0, 1, 2, 3, 4};
    if (c.method == "concat") s.push_back(9);
    else s.insert(s.end(), {5, 6, 7});
    write_results(dir, s);
  }
  const GatherSummary sum = gather(out.string());
  std::ifstream in(sum.study_json);
  const json j = json::parse(in);
  REQUIRE(j["comparisons"].size() == 4);
  const json& c = j["comparisons"][0];
  CHECK(c["ci_family_level"].get<double>() == Approx(1 - 0.05 / 4));
  CHECK(c["ci_family_points"][0].get<double>() <= c["ci95_points"][0].get<double>());
  CHECK(c["ci_family_points"][1].get<double>() >= c["ci95_points"][1].get<double>());
  CHECK(c["ci_family_points"][1].get<double>() - c["ci_family_points"][0].get<double>() >
        c["ci95_points"][1].get<double>() - c["ci95_points"][0].get<double>());
  CHECK(sum.markdown.find("98.75% CI (family)") != std::string::npos);
  fs::remove_all(out);
}
