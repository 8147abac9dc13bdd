// gap-eval's rollouts in lockstep: the scripted expert through the same harness succeeds, the
// whole evaluation is deterministic (the same results twice), --record logs rollouts, and a
// policy's phase estimator keeps its lag through the harness (PHASE stamped as gap-infer does).
#include <catch2/catch.hpp>

#include <gap/episode_t.hpp>
#include <gap/phase_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/inference/evaluator.hpp"

using namespace gap::inference;

namespace {
std::vector<RolloutResult> run_expert(const std::string& task, int episodes) {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = false;
  gap::controller::ServoConfig servo;
  Evaluator eval(robot, sim, servo, {});
  EvalPlan plan;
  plan.task = task;
  plan.episodes = episodes;
  plan.seeds = 1;
  return eval.run("expert", expert_actor(), plan);
}
}  // namespace

TEST_CASE("the expert through the evaluation harness succeeds, deterministically", "[eval]") {
  const auto a = run_expert("pick_place", 2);
  REQUIRE(a.size() == 2);
  for (const auto& r : a) {
    CHECK(r.success);
    CHECK(r.steps > 10);
    CHECK(r.duration_s > 1.0);
    CHECK(r.task == "pick_place");
  }
  CHECK(a[0].placement_seed != a[1].placement_seed);
  const auto b = run_expert("pick_place", 2);
  REQUIRE(b.size() == 2);
  for (size_t i = 0; i < a.size(); ++i) {
    CHECK(a[i].success == b[i].success);
    CHECK(a[i].steps == b[i].steps);
    CHECK(a[i].duration_s == b[i].duration_s);
  }
}

TEST_CASE("unknown task, placement or perturbation are configuration errors", "[eval]") {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = false;
  Evaluator eval(robot, sim, gap::controller::ServoConfig{}, {});
  EvalPlan plan;
  plan.episodes = 1;
  plan.task = "juggling";
  CHECK_THROWS_AS(eval.run("x", expert_actor(), plan), gap::ConfigError);
  plan.task = "pick_place";
  plan.placement = "moon";
  CHECK_THROWS_AS(eval.run("x", expert_actor(), plan), gap::ConfigError);
  plan.placement = "id";
  plan.perturbation = "fog";
  CHECK_THROWS_AS(eval.run("x", expert_actor(), plan), gap::ConfigError);
}

TEST_CASE("recording: one readable LCM log per rollout, with the episode in it", "[eval]") {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = false;
  Evaluator eval(robot, sim, gap::controller::ServoConfig{}, {});
  EvalPlan plan;
  plan.task = "pick_place";
  plan.episodes = 1;
  plan.record_dir = (std::filesystem::temp_directory_path() / ("gap_eval_record_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(plan.record_dir);
  const auto r = eval.run("expert", expert_actor(), plan);
  REQUIRE(r.size() == 1);
  CHECK(r[0].success);
  const auto path = std::filesystem::path(plan.record_dir) / "expert_id_s0_e0.lcmlog";
  REQUIRE(std::filesystem::exists(path));
  lcm::LogFile log(path.string(), "r");
  REQUIRE(log.good());
  std::map<std::string, int> count;
  std::vector<int> episode_events;
  int64_t last_stamp = -1;
  bool monotonic = true;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    ++count[ev->channel];
    monotonic = monotonic && ev->timestamp >= last_stamp;
    last_stamp = ev->timestamp;
    if (ev->channel == gap::channels::kEpisode) {
      gap::episode_t e;
      REQUIRE(e.decode(ev->data, 0, ev->datalen) == ev->datalen);
      episode_events.push_back(e.event);
    }
  }
  CHECK(monotonic);  // sim time
  CHECK(episode_events == std::vector<int>{gap::episode_t::EVENT_START, gap::episode_t::EVENT_STOP});
  CHECK(count[gap::channels::kArmState] > 1000);
  CHECK(count[gap::channels::kPolicyAction] == r[0].steps);
  std::filesystem::remove_all(plan.record_dir);
}

namespace {
/// Holds the newest pose (one step chunks), no cameras: just enough to drive InferNode.
class HoldPolicy final : public PolicyBackend {
 public:
  std::string model_id() const override { return "hold"; }
  std::string device() const override { return "cpu"; }
  int history() const override { return 2; }
  int horizon() const override { return 1; }
  double dt() const override { return 0.1; }
  std::vector<CameraInput> cameras() const override { return {}; }
  bool act(const std::vector<const Observation*>& h, std::vector<ChunkStep>* out) override {
    ChunkStep s;
    s.position = h.back()->ee_position;
    s.orientation = h.back()->ee_orientation;
    s.gripper = h.back()->gripper;
    out->assign(1, s);
    return true;
  }
};

/// Like the checkpoint's LSTM: update(s_t) returns the estimate of the previous tick.
class LaggingPhase final : public PhaseEstimator {
 public:
  std::string model_id() const override { return "lag1"; }
  double update(const gap::trainer::State7&) override { return 0.25; }
  int lag() const override { return 1; }
  void reset() override {}
};
}  // namespace

TEST_CASE("a lag-1 phase estimator through the harness stamps PHASE with the previous tick", "[eval]") {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = false;
  Evaluator eval(robot, sim, gap::controller::ServoConfig{}, {});
  HoldPolicy policy;
  LaggingPhase phase;
  EvalPlan plan;
  plan.task = "pick_place";
  plan.episodes = 1;
  plan.time_limit_s = 1.0;  // 10 policy ticks
  plan.record_dir = (std::filesystem::temp_directory_path() / ("gap_eval_lag_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(plan.record_dir);
  const auto r = eval.run("hold", policy_actor(&policy, &phase, InferConfig{}), plan);
  REQUIRE(r.size() == 1);
  CHECK(r[0].steps > 0);
  lcm::LogFile log((std::filesystem::path(plan.record_dir) / "hold_id_s0_e0.lcmlog").string(), "r");
  REQUIRE(log.good());
  std::vector<gap::phase_t> msgs;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    if (ev->channel != gap::channels::kPhase) continue;
    gap::phase_t m;
    REQUIRE(m.decode(ev->data, 0, ev->datalen) == ev->datalen);
    msgs.push_back(m);
  }
  std::filesystem::remove_all(plan.record_dir);
  REQUIRE(msgs.size() >= 5);
  for (size_t i = 0; i < msgs.size(); ++i) {
    INFO("PHASE message " << i << ": utime " << msgs[i].utime << ", obs_utime " << msgs[i].obs_utime);
    CHECK(msgs[i].model_id == "lag1");
    CHECK(msgs[i].obs_utime < msgs[i].utime);  // lag 0 would stamp the tick itself
    if (i > 0) CHECK(msgs[i].obs_utime == msgs[i - 1].utime);  // the previous tick's ARM_STATE utime
  }
}
