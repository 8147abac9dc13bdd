// gap-sim: the MuJoCo stand-in for the arm (ARM_STATE / ARM_COMMAND, cameras, SIM_TASK).
#include <cstdio>

#include "gap/common/app.hpp"
#include "gap/common/log.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/sim_bridge/sim_node.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-sim: simulated gap6 arm with the manipulation tasks (MuJoCo 2.2)", "gap-sim"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  bool list_tasks = false;
  app.add_flag("--list-tasks", list_tasks, "Print the task names, one per line, and exit");
  gap::sim_bridge::SimConfig config;
  gap::ConfigSchema schema;
  config.bind(schema);
  app.footer("Configuration keys (--set key=value):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() {
    if (list_tasks) {
      for (const auto& t : gap::sim_bridge::task_specs()) std::printf("%s\n", t.name.c_str());
      return 0;
    }
    if (!gap::apply_standard_options(options, schema)) return 0;
    gap::install_stop_signal_handlers();
    gap::rt_log_start();
    gap::require_file("sim.robot", config.robot);  // a missing robot file is a configuration error (exit 2)
    const gap::RobotModel robot = gap::RobotModel::load(config.robot);
    gap::LcmNode node(options.lcm_url);
#ifdef GAP_SIM_GL_EGL
    gap::sim_bridge::SimNode sim(node, robot, config, gap::sim_bridge::egl_context_factory());
#else
    gap::sim_bridge::SimNode sim(node, robot, config, gap::sim_bridge::osmesa_context_factory());
#endif
    GAP_LOG_INFO("task %s, clock %s, lcm %s", config.task.c_str(), config.clock.c_str(), node.url().c_str());
    sim.run([] { return gap::stop_requested(); });
    const auto& c = sim.counters();
    const auto& w = sim.world().counters();
    GAP_LOG_INFO("stopped: %llu states, commands accepted %llu clamped %llu rejected %llu, missing %llu",
                 static_cast<unsigned long long>(c.states_published), static_cast<unsigned long long>(w.accepted),
                 static_cast<unsigned long long>(w.clamped), static_cast<unsigned long long>(w.rejected),
                 static_cast<unsigned long long>(c.commands_missing));
    gap::rt_log_flush();
    return 0;
  });
}
