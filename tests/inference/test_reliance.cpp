// gap-eval reliance: how far a policy's chunk follows the images versus the proprioception,
// on tiny checkpoints trained on the synthetic reach dataset (tests/trainer_policy). A
// vision-only policy is untouched by state perturbations (exactly 0), swapping an episode's
// images with its own gives exactly the natural prediction (follows_image undefined, never
// NaN), reliance.json has its per-phase groups, and bad inputs are one-line errors.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "run_process.hpp"

#include "../trainer_policy/synthetic.hpp"
#include "gap/inference/reliance.hpp"
#include "gap/trainer_policy/train.hpp"

using namespace gap::inference;
namespace fs = std::filesystem;
namespace tp = gap::trainer_policy;

namespace {

fs::path scratch() { return fs::path(GAP_BINARY_DIR) / "test-data" / ("reliance-" + std::to_string(getpid())); }

struct Cleanup {
  ~Cleanup() {
    std::error_code ec;
    fs::remove_all(scratch(), ec);
  }
} cleanup;

/// Reach episodes with a turning tool (theta differs from tool-down) and phase labels.
const std::string& dataset() {
  static const std::string d = [] {
    tp::testing::SyntheticSpec s;
    s.episodes = 6;
    s.length = 20;
    s.yaw_rate = 0.05;
    return tp::testing::make_synthetic_dataset((scratch() / "data").string(), s);
  }();
  return d;
}

/// A tiny policy of `method` trained for a few steps on dataset() (one per process and method).
std::string checkpoint(tp::Method m) {
  static std::map<tp::Method, std::string> done;
  if (done.count(m) > 0) return done[m];
  tp::TrainOptions o;
  o.data = dataset();
  o.out = (scratch() / (tp::to_string(m) + ".ckpt")).string();
  o.model = tp::testing::tiny_config(m, tp::Fusion::kConcat);
  o.epochs = 2;
  o.batch = 16;
  o.lr = 1e-3;
  o.seed = 3;
  o.threads = 1;
  o.loader_threads = 1;
  o.progress = false;
  o.diag_batches = 1;
  tp::train_policy(o);
  return done[m] = o.out;
}

RelianceOptions options(tp::Method m) {
  RelianceOptions o;
  o.policy = checkpoint(m);
  o.data = dataset();
  o.pairs = 3;
  o.threads = 1;
  return o;
}

std::string slurp(const fs::path& p) { return gap::testing::read_file(p.string()); }

/// Runs gap-eval with `args` (a shell fragment), stdout and stderr captured apart.
gap::testing::SplitResult gap_eval(const std::string& args) {
  fs::create_directories(scratch());
  return gap::testing::run_process_split(std::string(GAP_BINARY_DIR) + "/bin/gap-eval " + args,
                                         (scratch() / "gap-eval").string());
}

const RelianceGroup& group(const RelianceResult& r, const std::string& key) {
  for (const auto& g : r.groups)
    if (g.key == key) return g;
  FAIL("no group " << key);
  throw std::logic_error("unreachable");
}

}  // namespace

TEST_CASE("a vision-only policy: the state perturbations change its chunk by exactly 0", "[reliance]") {
  const RelianceResult v = run_reliance(options(tp::Method::kVision));
  CHECK(v.policy_method == "vision");
  CHECK(v.action_frame == "relative");  // the current position is added in float: still exactly 0
  REQUIRE(v.samples.size() > 20);
  for (const auto& s : v.samples) {
    INFO("pair " << s.pair << " t " << s.t);
    CHECK(s.tool_down_move_mm == 0.0);
    CHECK(s.position_noise_move_mm == 0.0);
    CHECK(s.natural_mean_mm > 0.0);
    REQUIRE(s.tool_down_ratio.has_value());
    CHECK(*s.tool_down_ratio == 0.0);
  }
  const RelianceGroup& all = group(v, "all");
  CHECK(*all.metrics.at("tool_down_move_mm").median == 0.0);
  CHECK(*all.metrics.at("position_noise_move_mm").mean == 0.0);
  CHECK(reliance_table(v).find("| all | " + std::to_string(v.samples.size()) + " |") != std::string::npos);
  // The same perturbations do move a policy that reads the state: the check can fail.
  const RelianceResult c = run_reliance(options(tp::Method::kConcat));
  CHECK(c.policy_method == "concat");
  CHECK(*group(c, "all").metrics.at("tool_down_move_mm").mean > 0.01);
  CHECK(*group(c, "all").metrics.at("position_noise_move_mm").mean > 0.01);
}

TEST_CASE("swapping an episode's images with its own gives exactly the natural prediction", "[reliance]") {
  RelianceOptions o = options(tp::Method::kConcat);
  o.explicit_pairs = {{0, 0}, {2, 2}, {0, 1}};
  const RelianceResult r = run_reliance(o);
  CHECK(r.pair_source == "explicit");
  int same = 0, defined = 0;
  for (const auto& s : r.samples) {
    INFO("pair " << s.episode_a << "," << s.episode_b << " t " << s.t);
    if (s.episode_a == s.episode_b) {
      ++same;
      CHECK(s.swap_move_mm == 0.0);
      CHECK(s.swap_last.to_state_mm == s.natural_last_mm);
      CHECK(s.swap_last.to_image_mm == s.natural_last_mm);
      CHECK(s.swap_first.to_state_mm == s.natural_first_mm);
      CHECK(s.swap_last.separation_mm == 0.0);
      CHECK_FALSE(s.swap_last.follows_image.has_value());  // undefined, not NaN
      CHECK_FALSE(s.swap_first.follows_image_xy.has_value());
      CHECK(s.swap_last.to_image_frame_mm == s.natural_last_mm);  // B's motion from A's position: A's own
      CHECK_FALSE(s.swap_last.follows_image_frame.has_value());
    } else if (s.swap_last.follows_image) {
      ++defined;
      CHECK(*s.swap_last.follows_image >= 0.0);
      CHECK(*s.swap_last.follows_image <= 1.0);
      if (s.swap_last.follows_image_frame) CHECK(*s.swap_last.follows_image_frame <= 1.0);
    }
  }
  CHECK(same == 40);
  CHECK(defined > 0);  // a real pair whose targets differ gives a score
  const std::string text = reliance_json(r);
  for (const char* bad : {"nan", "NaN", "inf"}) CHECK(text.find(bad) == std::string::npos);
  // Only the self-pairs: the score is undefined throughout, reported as null with its count.
  o.explicit_pairs = {{1, 1}};
  const auto j = nlohmann::json::parse(reliance_json(run_reliance(o)));
  const auto& f = j["groups"][0]["metrics"]["swap_last_follows_image"];
  CHECK(f["count"] == 0);
  CHECK(f["undefined"] == 20);
  CHECK(f["median"].is_null());
  CHECK(f["mean"].is_null());
  // Deterministic: the same pairs, subsample and numbers for the same seed; another seed differs.
  o.explicit_pairs.clear();
  o.pairs = 2;
  o.max_samples = 15;
  o.seed = 7;
  const auto a = nlohmann::json::parse(reliance_json(run_reliance(o)));
  const auto b = nlohmann::json::parse(reliance_json(run_reliance(o)));
  CHECK(a["samples"].size() == 15);
  CHECK(a["samples"] == b["samples"]);
  CHECK(a["pairs"] == b["pairs"]);
  o.seed = 8;
  CHECK(nlohmann::json::parse(reliance_json(run_reliance(o)))["samples"] != a["samples"]);
}

TEST_CASE("gap-eval reliance writes reliance.json with per-phase groups, a table and one line", "[reliance][process]") {
  const fs::path out = scratch() / "out";
  const std::string args = "reliance --policy " + checkpoint(tp::Method::kConcat) + " --data " + dataset() +
                           " --pairs 3 --max-samples 40 --seed 7 --threads 1 --out " + out.string() + " --log-level warn";
  const auto e = gap_eval(args);
  INFO(e.err);
  REQUIRE(e.code == 0);
  CHECK(std::count(e.out.begin(), e.out.end(), '\n') == 1);
  CHECK(e.out.find("reliance of ") == 0);
  CHECK(e.out.find("reliance.json") != std::string::npos);
  const auto j = nlohmann::json::parse(slurp(out / "reliance.json"));
  CHECK(j["format"] == "gap-reliance");
  CHECK(j["policy_method"] == "concat");
  CHECK(j["data"] == dataset());
  CHECK(j["pairs"].size() == 3);
  CHECK(j["samples_evaluated"] == 40);
  CHECK(j["samples"].size() == 40);
  CHECK(j["phase_labels"] == true);
  std::set<std::string> keys;
  for (const auto& g : j["groups"]) {
    keys.insert(g["kind"].get<std::string>() + ":" + g["key"].get<std::string>());
    for (const auto& name : reliance_metric_names()) {
      INFO(g["key"] << " " << name);
      REQUIRE(g["metrics"].contains(name));
      for (const char* k : {"count", "undefined", "median", "mean"}) CHECK(g["metrics"][name].contains(k));
    }
  }
  CHECK(keys == std::set<std::string>{"all:all", "rho:transition", "rho:steady", "expert_phase:0", "expert_phase:1"});
  CHECK(j["groups"][0]["samples"] == 40);
  CHECK(j["groups"][1]["samples"].get<int>() + j["groups"][2]["samples"].get<int>() == 40);
  CHECK(slurp(out / "reliance.md").find("| all | 40 |") != std::string::npos);
  for (const auto& p : fs::directory_iterator(out)) CHECK(p.path().filename().string().find(".tmp") == std::string::npos);
}

TEST_CASE("gap-eval reliance: bad inputs are one-line errors with the right exit code", "[reliance][process]") {
  const fs::path out = scratch() / "bad";
  const std::string data = dataset();
  SECTION("missing checkpoint") {
    const auto e = gap_eval("reliance --policy " + (scratch() / "nope.ckpt").string() + " --data " + data + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);  // a usage error, like every missing input file (docs/DEVELOPING.md)
    CHECK(e.err.find("nope.ckpt") != std::string::npos);
    CHECK(std::count(e.err.begin(), e.err.end(), '\n') == 1);
  }
  SECTION("a dataset with other cameras") {
    tp::testing::SyntheticSpec s;
    s.episodes = 2;
    s.length = 8;
    s.cameras = 1;
    const std::string one = tp::testing::make_synthetic_dataset((scratch() / "one-camera").string(), s);
    const auto e = gap_eval("reliance --policy " + checkpoint(tp::Method::kConcat) + " --data " + one + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 1);
    CHECK(e.err.find("cameras (front) differ from the policy's (front, wrist)") != std::string::npos);
    CHECK(std::count(e.err.begin(), e.err.end(), '\n') == 1);
  }
  SECTION("missing dataset") {
    const auto e = gap_eval("reliance --policy " + checkpoint(tp::Method::kConcat) + " --data " + (scratch() / "nodata").string() +
                            " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);  // a named input that is not there: a usage error (docs/DEVELOPING.md)
    CHECK(e.err.find("nodata") != std::string::npos);
    CHECK(std::count(e.err.begin(), e.err.end(), '\n') == 1);
  }
  SECTION("usage errors") {
    CHECK(gap_eval("reliance --data " + data + " --out " + out.string()).code == 2);  // no --policy
    CHECK(gap_eval("reliance --policy x --data " + data + " --pairs 0 --out " + out.string()).code == 2);
    CHECK(gap_eval("reliance --policy x --data " + data + " --pair 1 --out " + out.string()).code == 2);
  }
  SECTION("--help prints help and runs nothing") {
    const auto e = gap_eval("reliance --help --policy " + (scratch() / "nope.ckpt").string() + " --data x --out " + out.string());
    CHECK(e.code == 0);
    CHECK(e.out.find("--max-samples") != std::string::npos);
  }
  CHECK_FALSE(fs::exists(out / "reliance.json"));
}
