// gap-eval probe: linear probing of a frozen policy's visual branch on a small synthetic
// checkpoint and its dataset. The probe's loss falls, the policy's weights are untouched,
// probe.json has its fields; bad inputs are clear errors with a non-zero exit, not crashes.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "run_process.hpp"

#include "gap/inference/probe.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"
#include "gap/trainer_policy/policy.hpp"

using namespace gap::inference;
namespace fs = std::filesystem;

namespace {

struct Fixture {
  fs::path dir;
  std::string ckpt, data;
};

/// A checkpoint and its dataset, private to this test process (ctest runs cases in parallel).
const Fixture& fixture() {
  static const Fixture f = [] {
    Fixture x;
    x.dir = fs::path(GAP_BINARY_DIR) / "test-data" / ("probe-" + std::to_string(getpid()));
    fs::remove_all(x.dir);
    SyntheticCheckpointOptions o;
    o.episodes = 6;
    o.steps_per_episode = 20;
    o.image_size = 32;
    o.method = "concat";
    x.ckpt = make_synthetic_checkpoint(x.dir.string(), o);
    x.data = (x.dir / "dataset-cpu-small").string();
    return x;
  }();
  return f;
}

struct Cleanup {
  ~Cleanup() {
    std::error_code ec;
    fs::remove_all(fs::path(GAP_BINARY_DIR) / "test-data" / ("probe-" + std::to_string(getpid())), ec);
  }
} cleanup;

std::string slurp(const fs::path& p) { return gap::testing::read_file(p.string()); }

/// Runs gap-eval with `args` (a shell fragment), stdout and stderr captured apart.
gap::testing::SplitResult gap_eval(const std::string& args) {
  return gap::testing::run_process_split(std::string(GAP_BINARY_DIR) + "/bin/gap-eval " + args,
                                         (fixture().dir / "gap-eval").string());
}

}  // namespace

TEST_CASE("the probe trains on frozen features: loss falls, weights unchanged", "[probe]") {
  const Fixture& f = fixture();
  ProbeOptions o;
  o.policy = f.ckpt;
  o.data = f.data;
  o.epochs = 40;
  o.batch = 16;
  o.lr = 3e-3;
  const std::string before = slurp(f.ckpt);
  const ProbeResult r = run_probe(o);
  CHECK(r.policy_method == "concat");
  CHECK(r.train_samples > 0);
  CHECK(r.val_samples > 0);
  CHECK(r.target_dim == 9 * 8);
  REQUIRE(r.runs.size() == 2);  // vision and proprio
  for (const auto& p : r.runs) {
    INFO(p.features);
    CHECK(p.dim == 64);
    REQUIRE(p.train_loss.size() == 40);
    REQUIRE(p.val_mse.size() == 40);
    CHECK(p.train_loss.back() < 0.5 * p.train_loss.front());  // it learns
    CHECK(p.train.all < p.train_loss.front());
    CHECK(std::isfinite(p.val.all));
  }
  CHECK(r.runs[0].features == "vision");
  CHECK(r.runs[1].features == "proprio");
  CHECK(r.baseline_val.all > 0.0);
  // Frozen: the weights' digest is unchanged, equals that of a freshly loaded policy, and
  // the checkpoint file is untouched.
  CHECK(r.weights_digest_before == r.weights_digest_after);
  CHECK(gap::trainer_policy::Policy::load(f.ckpt).weights_digest() == r.weights_digest_before);
  CHECK(slurp(f.ckpt) == before);
  // The digest does see a change of weights: another checkpoint has another digest.
  SyntheticCheckpointOptions other;
  other.episodes = 3;
  other.image_size = 32;
  other.method = "vision";
  const std::string vision = make_synthetic_checkpoint((f.dir / "other").string(), other);
  CHECK(gap::trainer_policy::Policy::load(vision).weights_digest() != r.weights_digest_before);
  // Deterministic for a seed.
  o.epochs = 3;
  const ProbeResult a = run_probe(o), b = run_probe(o);
  CHECK(a.runs[0].train_loss == b.runs[0].train_loss);
  CHECK(a.runs[0].val.all == b.runs[0].val.all);
}

TEST_CASE("a vision-only policy has no proprio probe, and the mlp head works", "[probe]") {
  const Fixture& f = fixture();
  SyntheticCheckpointOptions vo;
  vo.episodes = 6;
  vo.steps_per_episode = 20;
  vo.image_size = 32;
  vo.method = "vision";
  const std::string vision = make_synthetic_checkpoint((f.dir / "vision").string(), vo);
  ProbeOptions o;
  o.policy = vision;
  o.data = f.data;  // any dataset with the policy's cameras and horizon
  o.epochs = 5;
  o.head = "mlp";
  const ProbeResult r = run_probe(o);
  CHECK(r.policy_method == "vision");
  REQUIRE(r.runs.size() == 1);
  CHECK(r.runs[0].features == "vision");
  CHECK(r.weights_digest_before == r.weights_digest_after);
}

TEST_CASE("gap-eval probe writes probe.json and a table", "[probe][process]") {
  const Fixture& f = fixture();
  const fs::path out = f.dir / "out";
  const auto e = gap_eval("probe --policy " + f.ckpt + " --data " + f.data + " --epochs 12 --out " + out.string() +
                          " --eval-data " + f.data + " --log-level warn");
  INFO(e.err);
  REQUIRE(e.code == 0);
  const auto j = nlohmann::json::parse(slurp(out / "probe.json"));
  for (const char* k : {"policy", "data", "head", "epochs", "policy_method", "train_samples", "val_samples",
                        "target_dim", "baseline_val_mse", "policy_val_mse", "probes", "frozen",
                        "weights_digest_before", "weights_digest_after", "extract_s", "train_s"})
    CHECK(j.contains(k));
  CHECK(j["frozen"] == true);
  CHECK(j["epochs"] == 12);
  CHECK(j["head"] == "linear");
  REQUIRE(j["probes"].size() == 2);
  const auto& v = j["probes"][0];
  CHECK(v["features"] == "vision");
  CHECK(v["train_loss"].size() == 12);
  CHECK(v["train_loss"].back().get<double>() < v["train_loss"].front().get<double>());
  for (const char* k : {"all", "position", "orientation", "gripper"}) CHECK(v["val_mse"].contains(k));
  CHECK(v.contains("val_r2"));
  // --eval-data: every sample of the second dataset (here the same one) evaluated too.
  CHECK(j["eval_samples"].get<int64_t>() == j["train_samples"].get<int64_t>() + j["val_samples"].get<int64_t>());
  CHECK(j.contains("baseline_eval_mse"));
  CHECK(j.contains("policy_eval_mse"));
  CHECK(v["eval_mse"].contains("all"));
}

TEST_CASE("gap-eval probe: bad checkpoints and datasets are clear errors, not crashes", "[probe][process]") {
  const Fixture& f = fixture();
  const fs::path out = f.dir / "bad";
  SECTION("missing checkpoint") {
    const auto e = gap_eval("probe --policy " + (f.dir / "nope.ckpt").string() + " --data " + f.data + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);  // a usage error, like every missing input file (docs/DEVELOPING.md)
    CHECK(e.err.find("nope.ckpt") != std::string::npos);
  }
  SECTION("garbage file") {
    const fs::path bad = f.dir / "garbage.ckpt";
    std::ofstream(bad) << "this is not a checkpoint\n";
    const auto e = gap_eval("probe --policy " + bad.string() + " --data " + f.data + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 1);
    CHECK(e.err.find("error") != std::string::npos);
  }
  SECTION("truncated checkpoint") {
    const std::string bytes = slurp(f.ckpt);
    const fs::path bad = f.dir / "truncated.ckpt";
    std::ofstream(bad, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    const auto e = gap_eval("probe --policy " + bad.string() + " --data " + f.data + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 1);
  }
  SECTION("a checkpoint file that is a directory") {
    const auto e = gap_eval("probe --policy " + f.dir.string() + " --data " + f.data + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);  // not a file: a usage error
  }
  SECTION("missing dataset") {
    const auto e = gap_eval("probe --policy " + f.ckpt + " --data " + (f.dir / "nodata").string() + " --out " + out.string());
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);  // a named input that is not there: a usage error (docs/DEVELOPING.md)
  }
  SECTION("missing options") {
    const auto e = gap_eval("probe --data " + f.data);
    CHECK_FALSE(e.signaled);
    CHECK(e.code == 2);
  }
  CHECK_FALSE(fs::exists(out / "probe.json"));
}
