// Collection (gap-collect) and evaluation (gap-eval) run one lockstep episode loop: the same
// seeds give the same canonical log (log_digest.hpp) twice, and collecting an episode with the
// expert writes the same log as evaluating the expert on that placement.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "gap/inference/evaluator.hpp"
#include "gap/sim_bridge/collect.hpp"
#include "log_digest.hpp"

namespace fs = std::filesystem;

namespace {

constexpr int64_t kSeed = 100000;

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gap_lockstep_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(p);
  return p;
}

gap::sim_bridge::SimConfig sim_config() {
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = false;
  return sim;
}

gap::sim_bridge::CollectSummary collect(const std::string& task, const fs::path& dir, int episodes) {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::CollectConfig c;
  c.task = task;
  c.episodes = episodes;
  c.seed = kSeed;
  c.out_dir = dir.string();
  c.dart_std = 0.0;  // the evaluator's expert runs without execution noise
  gap::sim_bridge::Collector collector(robot, sim_config(), gap::controller::ServoConfig{},
                                       gap::sim_bridge::ExpertConfig{}, c);
  return collector.run();
}

std::vector<gap::inference::RolloutResult> evaluate_expert(const std::string& task, const fs::path& dir,
                                                           int episodes) {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::inference::Evaluator eval(robot, sim_config(), gap::controller::ServoConfig{}, {});
  gap::inference::EvalPlan plan;
  plan.task = task;
  plan.episodes = episodes;
  plan.seeds = 1;
  plan.seed_base = kSeed;  // rollout e: placement seed kSeed + e, as collection episode e
  plan.record_dir = dir.string();
  return eval.run("expert", gap::inference::expert_actor(), plan);
}

std::string episode_log(const fs::path& dir, int e) {
  char name[64];
  std::snprintf(name, sizeof(name), "episode_%05d.lcmlog", e);
  return (dir / name).string();
}

std::string rollout_log(const fs::path& dir, int e) {
  return (dir / ("expert_id_s0_e" + std::to_string(e) + ".lcmlog")).string();
}

}  // namespace

TEST_CASE("lockstep collection writes the same canonical log for the same seeds", "[lockstep]") {
  const auto a = scratch("collect_a");
  const auto b = scratch("collect_b");
  const auto sa = collect("pick_place", a, 2);
  const auto sb = collect("pick_place", b, 2);
  REQUIRE(sa.episodes.size() == 2);
  REQUIRE(sb.episodes.size() == 2);
  for (int e = 0; e < 2; ++e) {
    const auto da = gap::testing::log_digest(episode_log(a, e));
    const auto db = gap::testing::log_digest(episode_log(b, e));
    REQUIRE(da.readable);
    REQUIRE(db.readable);
    std::printf("collect pick_place seed %lld: digest %016llx, %lld events\n", static_cast<long long>(kSeed + e),
                static_cast<unsigned long long>(da.hash), static_cast<long long>(da.events));
    CHECK(da.events > 1000);
    CHECK(da.hash == db.hash);
    CHECK(sa.episodes[e].success);
    CHECK(sa.episodes[e].duration_s == sb.episodes[e].duration_s);
    CHECK(sa.episodes[e].steps == sb.episodes[e].steps);
  }
  fs::remove_all(a);
  fs::remove_all(b);
}

TEST_CASE("collecting an episode with the expert and evaluating the expert run the same loop", "[lockstep]") {
  for (const std::string task : {"pick_place", "assembly"}) {
    const auto c = scratch("collect_" + task);
    const auto v = scratch("eval_" + task);
    const auto collected = collect(task, c, 2);
    const auto evaluated = evaluate_expert(task, v, 2);
    REQUIRE(collected.episodes.size() == 2);
    REQUIRE(evaluated.size() == 2);
    for (int e = 0; e < 2; ++e) {
      INFO(task << " episode " << e);
      const auto dc = gap::testing::log_digest(episode_log(c, e));
      const auto dv = gap::testing::log_digest(rollout_log(v, e));
      REQUIRE(dc.readable);
      REQUIRE(dv.readable);
      std::printf("%s seed %lld: collect %016llx (%lld events), eval %016llx (%lld events)\n", task.c_str(),
                  static_cast<long long>(kSeed + e), static_cast<unsigned long long>(dc.hash),
                  static_cast<long long>(dc.events), static_cast<unsigned long long>(dv.hash),
                  static_cast<long long>(dv.events));
      CHECK(dc.per_channel == dv.per_channel);
      CHECK(dc.hash == dv.hash);
      CHECK(collected.episodes[e].success == evaluated[e].success);
      CHECK(collected.episodes[e].duration_s == evaluated[e].duration_s);
      CHECK(collected.episodes[e].steps == evaluated[e].steps);
    }
    fs::remove_all(c);
    fs::remove_all(v);
  }
}
