// gap-eval's rollouts in lockstep: the scripted expert through the same harness succeeds, the
// whole evaluation is deterministic (the same results twice), and --record logs rollouts.
#include <catch2/catch.hpp>

#include <gap/episode_t.hpp>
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
  gap::sim::SimConfig sim;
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
  gap::sim::SimConfig sim;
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
  gap::sim::SimConfig sim;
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
