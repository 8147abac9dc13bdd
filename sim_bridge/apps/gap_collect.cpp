// gap-collect: scripted demonstrations in lockstep (sim + servo + expert in one process over
// memq://), one LCM log per episode plus summary.json.
#include <cstdio>
#include <filesystem>
#include <system_error>

#include "gap/common/app.hpp"
#include "gap/common/log.hpp"
#include "gap/sim_bridge/collect.hpp"

namespace {

/// The command line's shortcuts for collect.* keys (a flag given overrides the config file).
struct CollectFlags {
  std::string task, out, placement, perturbation;
  int64_t episodes = 0, seed = 0;
  double dart = -1.0;
  bool no_cameras = false;
  bool live = false;
  std::string logger = "lcm-logger";

  void add(CLI::App& app) {
    app.add_option("--task", task, "Task (gap-sim --list-tasks)");
    app.add_option("--episodes", episodes, "Number of episodes")->check(CLI::Range(int64_t{1}, int64_t{1000000}));
    app.add_option("--out", out, "Output directory");
    app.add_option("--placement", placement, "id | ood")->check(CLI::IsMember({"id", "ood"}));
    app.add_option("--perturbation", perturbation, "table-color | object-color | lighting");
    app.add_option("--seed", seed, "Seed of the first episode (episode i: seed + i)");
    app.add_option("--dart", dart,
                   "Execution noise of the expert [m] (DART: clean labels on EXPERT_ACTION); default: the task's, 0: off")
        ->check(CLI::Range(0.0, 0.1));
    app.add_flag("--no-cameras", no_cameras, "Do not render camera frames (faster; logs without images)");
    app.add_flag("--live", live,
                 "Live mode: drive running gap-sim / gap-servo / gap-expert processes (launch/sim.toml) over "
                 "--lcm-url with SIM_CONTROL and record each episode with lcm-logger");
    app.add_option("--logger", logger, "live mode: the lcm-logger executable (\"\" = no logs)");
  }

  void apply(const CLI::App& app, gap::sim_bridge::CollectConfig* collect, gap::sim_bridge::SimConfig* sim) const {
    if (app.count("--task") > 0) collect->task = task;
    if (app.count("--episodes") > 0) collect->episodes = episodes;
    if (app.count("--out") > 0) collect->out_dir = out;
    if (app.count("--placement") > 0) collect->placement = placement;
    if (app.count("--perturbation") > 0) collect->perturbation = perturbation;
    if (app.count("--seed") > 0) collect->seed = seed;
    if (app.count("--dart") > 0) collect->dart_std = dart;
    if (no_cameras) sim->camera.enabled = false;
    if (gap::sim_bridge::find_task(collect->task) == nullptr)
      throw gap::ConfigError("--task", "collect.task", "unknown task '" + collect->task + "'");
  }

  /// The named inputs, before --out is created: a path that is not there is a usage error.
  void check_inputs(const gap::sim_bridge::SimConfig& sim, const gap::controller::ServoConfig& servo) const {
    if (live) {
      if (!logger.empty()) gap::require_executable("--logger", logger);
      return;  // the live processes load their own robot and scenes
    }
    gap::require_file("sim.robot", sim.robot);
    gap::require_file("servo.robot", servo.robot);
    gap::require_directory("sim.models_dir", sim.models_dir);
  }

  /// --out, made now so that a directory it cannot make is a usage error in one line (not a
  /// filesystem_error later).
  static void make_out(const gap::sim_bridge::CollectConfig& collect) {
    std::error_code ec;
    if (!collect.out_dir.empty()) std::filesystem::create_directories(collect.out_dir, ec);
    if (ec) throw gap::ConfigError("--out", "collect.out_dir", "cannot create '" + collect.out_dir + "': " + ec.message());
  }
};

void print_summary(const gap::sim_bridge::CollectConfig& collect, const gap::sim_bridge::CollectSummary& s,
                   const char* mode) {
  std::printf("%s%s: %zu episodes, success rate %.3f, %.1f s wall; %s/summary.json\n", collect.task.c_str(), mode,
              s.episodes.size(), s.success_rate, s.wall_s, collect.out_dir.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-collect: record scripted demonstrations (LCM logs + summary.json)", "gap-collect"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  CollectFlags flags;
  flags.add(app);
  gap::sim_bridge::SimConfig sim;
  gap::controller::ServoConfig servo;
  gap::sim_bridge::ExpertConfig expert;
  gap::sim_bridge::CollectConfig collect;
  gap::ConfigSchema schema;
  sim.bind(schema);
  servo.bind(schema);
  expert.bind(schema);
  collect.bind(schema);
  app.footer("Configuration keys (--set key=value):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() {
    if (!gap::apply_standard_options(options, schema)) return 0;
    flags.apply(app, &collect, &sim);
    flags.check_inputs(sim, servo);
    CollectFlags::make_out(collect);
    gap::rt_log_start();
    if (flags.live) {
      gap::install_stop_signal_handlers();
      print_summary(collect, gap::sim_bridge::run_live_collection(collect, gap::resolve_lcm_url(options.lcm_url), flags.logger),
                    " (live)");
      return 0;
    }
    const gap::RobotModel robot = gap::RobotModel::load(sim.robot);
    gap::sim_bridge::Collector collector(robot, sim, servo, expert, collect, gap::sim_bridge::osmesa_context_factory());
    print_summary(collect, collector.run(), "");
    gap::rt_log_flush();
    return 0;
  });
}
