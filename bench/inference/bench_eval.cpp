// gap-bench eval: real-time factor of lockstep evaluation with the cpu-small policy in the
// loop (two cameras rendered at 128x128, 10 Hz), beside the expert on the same harness and
// the same scene without cameras. Prints one JSON object.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/evaluator.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"

using namespace gap::inference;

namespace {
nlohmann::json run(const std::string& label, const ActorFactory& actor, bool cameras, const std::string& task,
                   int episodes, double time_limit) {
  const auto robot = gap::RobotModel::load(gap::default_robot_path());
  gap::sim_bridge::SimConfig sim;
  sim.camera.enabled = cameras;
  Evaluator eval(robot, sim, gap::controller::ServoConfig{}, cameras ? gap::sim_bridge::osmesa_context_factory() : gap::sim_bridge::GlContextFactory{});
  EvalPlan plan;
  plan.task = task;
  plan.episodes = episodes;
  plan.time_limit_s = time_limit;
  const int64_t t0 = gap::monotonic_us();
  const auto results = eval.run(label, actor, plan);
  const double wall = static_cast<double>(gap::monotonic_us() - t0) * 1e-6;
  double sim_s = 0;
  int successes = 0;
  for (const auto& r : results) {
    sim_s += r.duration_s;
    successes += r.success ? 1 : 0;
  }
  return {{"actor", label}, {"cameras", cameras}, {"episodes", episodes}, {"sim_s", sim_s}, {"wall_s", wall},
          {"realtime_factor", sim_s / wall}, {"successes", successes}};
}
struct Options {
  std::string ckpt, task = "pick_place", work = "/tmp/gap-bench-eval";
  int episodes = 2, threads = 2;
  double time_limit = 10.0;
};

int run_bench(Options o) {
  if (!o.ckpt.empty()) gap::require_file("--checkpoint", o.ckpt);  // a typo: exit 2 before any work
  if (o.ckpt.empty() && std::filesystem::exists(o.work + "/cpu-small.ckpt")) o.ckpt = o.work + "/cpu-small.ckpt";
  if (o.ckpt.empty()) {
    SyntheticCheckpointOptions so;
    so.threads = o.threads;
    o.ckpt = make_synthetic_checkpoint(o.work, so);
  }
  auto backends = load_checkpoint(o.ckpt, "cpu", o.threads);
  InferConfig cfg;
  cfg.threads = o.threads;
  nlohmann::json out;
  out["benchmark"] = "eval";
  out["task"] = o.task;
  out["policy_cpu_small"] =
      run("cpu-small", policy_actor(backends.policy.get(), backends.phase.get(), cfg), true, o.task, o.episodes, o.time_limit);
  out["expert_with_cameras"] = run("expert", expert_actor(), true, o.task, o.episodes, o.time_limit);
  out["expert_no_cameras"] = run("expert", expert_actor(), false, o.task, o.episodes, o.time_limit);
  out["target_policy_realtime_factor"] = 2.0;
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench eval: lockstep evaluation speed with inference in the loop (JSON on stdout)", "gap-bench eval"};
  Options o;
  app.add_option("--checkpoint", o.ckpt, "cpu-small checkpoint (default: build a synthetic one)");
  app.add_option("--task", o.task)->capture_default_str();
  app.add_option("--episodes", o.episodes)->capture_default_str();
  app.add_option("--time-limit", o.time_limit, "seconds of sim time per rollout (a failing policy runs to it)")->capture_default_str();
  app.add_option("--threads", o.threads)->capture_default_str();
  app.add_option("--work", o.work)->capture_default_str();
  return gap::run_main(app, argc, argv, [&] { return run_bench(o); });
}
