// Training / run-time parity of the observation (docs/dataset-format.md "Alignment",
// docs/inference.md "How a tick works"): an observation at policy tick t is the ARM_STATE with
// utime t and, per camera, the newest frame with utime <= t received before that ARM_STATE.
//
// A real lockstep collection (sim + servo + expert, cameras on) is recorded as gap-collect
// records it; the dataset is built from the logs with gap::trainer::build_dataset; the same
// logs are replayed, event by event in log order, into a real InferNode (synchronous, memq://)
// whose policy only records the histories it is given. For every dataset sample the node's
// history (H states, H frames per camera at the dataset's resolution, padded at an episode's
// start) must equal, bit for bit, what training feeds the network: the dataset's samples at
// the loader's history indices, and the loader's own batch (BatchLoader, compiled in from
// trainer/policy/src: it is torch-free). One policy call per dataset sample.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <numeric>
#include <ostream>
#include <string>
#include <vector>

#include "gap/common/lcm_node.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/inference/evaluator.hpp"
#include "gap/inference/infer_node.hpp"
#include "gap/sim_bridge/camera.hpp"
#include "gap/sim_bridge/collect.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "pairing_log.hpp"

namespace fs = std::filesystem;
using namespace gap::inference;

namespace {

constexpr int kH = 5;                    // the paper's history
constexpr int kDataW = 24, kDataH = 18;  // dataset / policy resolution
constexpr int kSimW = 48, kSimH = 36;    // rendered (resized by both sides, INTER_AREA)

/// Records every history it is given; the chunk it returns is irrelevant here.
class CapturingBackend final : public PolicyBackend {
 public:
  CapturingBackend(int horizon, std::vector<CameraInput> cameras) : horizon_(horizon), cameras_(std::move(cameras)) {}
  std::vector<std::vector<Observation>> calls;

  std::string model_id() const override { return "capture"; }
  std::string device() const override { return "cpu"; }
  int history() const override { return kH; }
  int horizon() const override { return horizon_; }
  double dt() const override { return 0.1; }
  std::vector<CameraInput> cameras() const override { return cameras_; }
  bool act(const std::vector<const Observation*>& h, std::vector<ChunkStep>* out) override {
    std::vector<Observation> copy;
    for (const Observation* o : h) copy.push_back(*o);
    calls.push_back(std::move(copy));
    out->assign(static_cast<size_t>(horizon_), ChunkStep{});
    for (auto& s : *out) {
      s.position = h.back()->ee_position;
      s.orientation = h.back()->ee_orientation;
      s.gripper = h.back()->gripper;
    }
    return true;
  }

 private:
  int horizon_;
  std::vector<CameraInput> cameras_;
};

/// A phase estimator with a lag, so that the node's PHASE path runs as with a checkpoint.
class LaggingPhase final : public PhaseEstimator {
 public:
  std::string model_id() const override { return "lag1"; }
  double update(const gap::trainer::State7&) override { return 0.5; }
  int lag() const override { return 1; }
  void reset() override {}
};

fs::path scratch(const std::string& name) {
  const fs::path p = fs::path(GAP_BINARY_DIR) / "tests" / ("inference_parity_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

const std::string& robot_path() {
  static const std::string p = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  return p;
}

gap::sim_bridge::SimConfig sim_config() {
  gap::sim_bridge::SimConfig sim;
  sim.robot = robot_path();
  sim.models_dir = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models";
  sim.camera.enabled = true;
  sim.camera.width = kSimW;
  sim.camera.height = kSimH;
  return sim;
}

/// Two lockstep pick_place episodes as gap-collect writes them (one log each).
std::vector<std::string> collect_logs(const fs::path& dir) {
  const auto robot = gap::RobotModel::load(robot_path());
  gap::controller::ServoConfig servo;
  servo.robot = robot_path();
  gap::sim_bridge::ExpertConfig expert;
  gap::sim_bridge::CollectConfig c;
  c.task = "pick_place";
  c.episodes = 2;
  c.seed = 3;
  c.out_dir = dir.string();
  gap::sim_bridge::Collector collector(robot, sim_config(), servo, expert, c, gap::sim_bridge::osmesa_context_factory());
  const auto summary = collector.run();
  std::vector<std::string> logs;
  for (const auto& e : summary.episodes) {
    INFO("episode " << e.episode << " success " << e.success);
    REQUIRE(e.success);
    logs.push_back((dir / e.log_file).string());
  }
  return logs;
}

/// What a replay found, sample by sample (see check_parity).
struct Parity {
  int64_t samples = 0, calls = 0, missing = 0, state_mismatch = 0, frame_mismatch = 0, loader_mismatch = 0;
  int64_t padded = 0;  // history steps that repeat an episode's first sample
};

std::ostream& operator<<(std::ostream& o, const Parity& r) {
  return o << "samples " << r.samples << ", policy calls " << r.calls << ", samples without a call " << r.missing
           << ", state mismatches " << r.state_mismatch << ", frame mismatches " << r.frame_mismatch
           << ", loader mismatches " << r.loader_mismatch << ", padded steps " << r.padded;
}

/// One policy call per dataset sample, and every history identical to the dataset's and
/// the loader's.
void check_identical(const Parity& r) {
  INFO(r);
  CHECK(r.calls == r.samples);
  CHECK(r.missing == 0);
  CHECK(r.state_mismatch == 0);
  CHECK(r.frame_mismatch == 0);
  CHECK(r.loader_mismatch == 0);
}

/// Builds the dataset of `logs`, replays the logs event by event (log order) into a
/// synchronous InferNode whose policy records its histories, and compares every sample's
/// history with the dataset at the loader's history indices and with the loader's batch.
Parity check_parity(const std::vector<std::string>& logs, const fs::path& ds_dir,
                    const gap::trainer::BuildOptions& opts) {
  const auto report = gap::trainer::build_dataset(logs, ds_dir.string(), opts);
  INFO(report.to_text());
  const auto ds = gap::trainer::Dataset::open(ds_dir.string());
  Parity r;
  r.samples = ds.num_samples();
  REQUIRE(r.samples > 0);
  CHECK(report.dropped.count("sample_state_inexact") == 0);
  const size_t C = ds.cameras().size();
  std::vector<CameraInput> cams;
  for (const auto& c : ds.cameras()) cams.push_back({c.name, c.width, c.height});

  gap::LcmNode node("memq://");
  auto backend_owner = std::make_unique<CapturingBackend>(ds.horizon(), cams);
  CapturingBackend& backend = *backend_owner;
  InferConfig cfg;
  cfg.synchronous = true;
  cfg.warmup_runs = 0;
  InferNode infer(node, std::move(backend_owner), std::make_unique<LaggingPhase>(), cfg);
  for (const auto& path : logs) {
    gap::trainer::LogReader reader(path);
    gap::trainer::LogEvent ev;
    while (reader.next(&ev)) {
      const std::string channel(ev.channel);
      if (channel == cfg.action_channel) continue;  // the recorded expert's chunks: not the node's input
      node.lcm().publish(channel, ev.data, static_cast<unsigned>(ev.size));
      node.handle_pending();
    }
  }
  r.calls = static_cast<int64_t>(backend.calls.size());
  std::map<int64_t, size_t> call_at;  // newest observation's utime -> call
  for (size_t k = 0; k < backend.calls.size(); ++k) {
    REQUIRE(backend.calls[k].size() == static_cast<size_t>(kH));
    CHECK(call_at.emplace(backend.calls[k].back().utime, k).second);
  }

  // What training feeds the network: the loader's batch of every sample, in order.
  gap::trainer_policy::LoaderSpec spec;
  std::vector<int64_t> all(static_cast<size_t>(r.samples));
  std::iota(all.begin(), all.end(), 0);
  gap::trainer_policy::fit_data_config(ds, all, spec.model);
  spec.model.history = kH;
  spec.model.image_height = spec.model.data_height;  // no resize: the frames as stored
  spec.model.image_width = spec.model.data_width;
  spec.shift = 0;
  spec.mask = false;
  spec.shuffle = false;
  spec.drop_last = false;
  spec.global_batch = static_cast<int>(r.samples);
  spec.threads = 0;
  gap::trainer_policy::BatchLoader loader(ds, all, spec);
  loader.start_epoch(0);
  gap::trainer_policy::HostBatch batch;
  REQUIRE(loader.next(batch));
  REQUIRE(batch.size == r.samples);
  REQUIRE(batch.index == all);

  constexpr int S = gap::trainer::kStateDim;
  int shown = 0;  // a few mismatches in the output, not thousands
  auto note = [&](const std::string& what) {
    if (shown++ < 8) UNSCOPED_INFO(what);
  };
  for (const auto& ep : ds.episodes()) {
    for (int64_t i = ep.start; i < ep.start + ep.length; ++i) {
      const auto it = call_at.find(ds.utime()[i]);
      if (it == call_at.end()) {
        ++r.missing;
        note("no policy call for sample " + std::to_string(i) + " at " + std::to_string(ds.utime()[i]));
        continue;
      }
      const std::vector<Observation>& h = backend.calls[it->second];
      for (int t = 0; t < kH; ++t) {
        // The loader's history index (trainer/policy/src/loader.cpp, BatchLoader::Impl::build):
        // the episode's first sample repeated at its start.
        const int64_t j = std::max(ep.start, i - (kH - 1) + t);
        if (j != i - (kH - 1) + t) ++r.padded;
        const Observation& o = h[static_cast<size_t>(t)];
        if (o.utime != ds.utime()[j] || std::memcmp(o.state.data(), ds.state() + j * S, sizeof(float) * S) != 0) {
          ++r.state_mismatch;
          note("sample " + std::to_string(i) + " step " + std::to_string(t) + ": the node's tick " +
               std::to_string(o.utime) + ", the dataset's " + std::to_string(ds.utime()[j]));
        }
        bool same_batch = true;
        float norm[S];
        gap::trainer_policy::normalize_state(o.state.data(), spec.model, norm);
        same_batch = std::memcmp(norm, batch.state.data() + (i * kH + t) * S, sizeof(norm)) == 0;
        for (size_t c = 0; c < C; ++c) {
          const size_t img = static_cast<size_t>(cams[c].width) * static_cast<size_t>(cams[c].height) * 3;
          if (o.images.at(c).size() != img) {
            ++r.frame_mismatch;
            same_batch = false;
            continue;
          }
          if (std::memcmp(o.images[c].data(), ds.images(c) + static_cast<size_t>(j) * img, img) != 0) {
            ++r.frame_mismatch;
            note("sample " + std::to_string(i) + " step " + std::to_string(t) + " camera " + cams[c].name +
                 ": another frame than the dataset's");
          }
          // The loader's frames: [B][H][C][h][w][3] (all cameras at one resolution).
          const size_t at = ((static_cast<size_t>(i) * kH + static_cast<size_t>(t)) * C + c) * img;
          same_batch = same_batch && std::memcmp(o.images[c].data(), batch.images.data() + at, img) == 0;
        }
        if (!same_batch) ++r.loader_mismatch;
      }
    }
  }
  return r;
}

}  // namespace

TEST_CASE("lockstep collection: the node's observation histories are the dataset's and the loader's, bit for bit",
          "[infer][parity]") {
  const fs::path dir = scratch("lockstep");
  const auto logs = collect_logs(dir);
  REQUIRE(logs.size() == 2);
  gap::trainer::BuildOptions opts;  // both cameras
  opts.image_width = kDataW;
  opts.image_height = kDataH;
  const Parity r = check_parity(logs, dir / "ds", opts);
  INFO(r);
  CHECK(r.samples > 20);
  check_identical(r);
  // Both episodes start with a padded history: (H - 1) + (H - 2) + ... + 1 steps each.
  CHECK(r.padded == 2 * kH * (kH - 1) / 2);
  fs::remove_all(dir);
}

TEST_CASE("frames that arrive after their tick's ARM_STATE: the node and the dataset pair the same older frame",
          "[infer][parity]") {
  const fs::path dir = scratch("late_frames");
  const std::string log = (dir / "a.lcmlog").string();
  const auto truth = gap::testing::pairing_log::write(log, 2, /*inexact_tail=*/false);
  gap::trainer::BuildOptions opts;
  opts.cameras = {{"wrist", "CAMERA_WRIST"}};
  opts.image_width = gap::testing::pairing_log::kSide;
  opts.image_height = gap::testing::pairing_log::kSide;
  const Parity r = check_parity({log}, dir / "ds", opts);
  INFO(r);
  int64_t expected = 0;
  for (const auto& t : truth) expected += static_cast<int64_t>(t.samples.size());
  CHECK(r.samples == expected);
  check_identical(r);
  // Episode 1's first tick has no frame yet (its frame came after its state): its history
  // starts, padded, at its second tick, in the dataset and in the node.
  CHECK(r.padded == 2 * kH * (kH - 1) / 2);
  fs::remove_all(dir);
}

TEST_CASE("gap-eval's lockstep harness: the policy acts from every rollout's first tick", "[infer][parity]") {
  const auto robot = gap::RobotModel::load(robot_path());
  gap::controller::ServoConfig servo;
  servo.robot = robot_path();
  Evaluator eval(robot, sim_config(), servo, gap::sim_bridge::osmesa_context_factory());
  CapturingBackend backend(9, {{"wrist", kDataW, kDataH}, {"front", kDataW, kDataH}});
  EvalPlan plan;
  plan.episodes = 2;
  plan.time_limit_s = 1.0;
  InferConfig cfg;
  const auto results = eval.run("capture", policy_actor(&backend, nullptr, cfg), plan);
  REQUIRE(results.size() == 2);
  // Split the calls into rollouts at the padded ones (all H observations of one tick).
  std::vector<std::vector<int64_t>> rollouts;  // newest utime of each call
  for (const auto& h : backend.calls) {
    REQUIRE(h.size() == static_cast<size_t>(kH));
    if (h.front().utime == h.back().utime) {
      for (const auto& o : h) {
        CHECK(o.utime == h.back().utime);
        CHECK(std::memcmp(o.state.data(), h.back().state.data(), sizeof(o.state)) == 0);
        for (size_t c = 0; c < 2; ++c) CHECK(o.images.at(c) == h.back().images.at(c));
      }
      rollouts.emplace_back();
    }
    REQUIRE(!rollouts.empty());  // the first call of all is a rollout's first tick
    rollouts.back().push_back(h.back().utime);
  }
  REQUIRE(rollouts.size() == 2);
  for (size_t r = 0; r < 2; ++r) {
    // Every 100 ms of sim time from the first tick on: 10 ticks in 1 s.
    REQUIRE(rollouts[r].size() >= 10);
    for (size_t k = 1; k < rollouts[r].size(); ++k) CHECK(rollouts[r][k] - rollouts[r][k - 1] == 100000);
    CHECK(results[r].steps == static_cast<int64_t>(rollouts[r].size()));
  }
}
