// gap-servo: the 1 kHz servo loop. Answers every ARM_STATE with one ARM_COMMAND, following
// POLICY_ACTION chunks within the robot's limits (docs/controller.md).
#include <CLI/CLI.hpp>

#include <cstdio>

#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/config.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/common/realtime.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_node.hpp"

int main(int argc, char** argv) {
  CLI::App app("gap-servo: 1 kHz servo loop: action chunks -> limit-respecting joint commands",
               "gap-servo");
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  bool realtime = false;
  app.add_flag("--realtime", realtime, "SCHED_FIFO, mlockall, affinity (same as servo.realtime.enable = true)");
  gap::controller::ServoConfig config;
  gap::ConfigSchema schema;
  config.bind(schema);
  app.footer("Configuration keys (--config FILE, --set key=value):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() -> int {
    if (!gap::apply_standard_options(options, schema)) return 0;
    config.robot = gap::resolve_path(schema.base_dir(), config.robot);
    gap::require_file("servo.robot", config.robot);  // a missing robot file is a configuration error (exit 2)
    const gap::RobotModel robot = gap::RobotModel::load(config.robot);
    gap::LcmNode node(options.lcm_url);
    gap::rt_log_start();
    gap::controller::ServoNode servo(node, robot, config);
    servo.guard_stalls(true);  // a stalled servo skips the ARM_STATEs queued meanwhile
    servo.source_timeout_on_wall_clock(true);  // live: a source is gone when silent on both clocks
    if (realtime || config.realtime) {
      gap::RealtimeOptions rt;
      rt.enable = true;
      rt.priority = config.realtime_priority;
      rt.cpu = config.realtime_cpu;
      const gap::RealtimeResult r = gap::apply_realtime(rt);
      if (!r.all_ok(rt)) {
        GAP_LOG_WARN("real-time settings refused: %s", r.message.c_str());
        if (config.realtime_required) return 1;
      } else {
        GAP_LOG_INFO("real-time: SCHED_FIFO %d%s", rt.priority, rt.cpu >= 0 ? ", pinned" : "");
      }
    }
    gap::install_stop_signal_handlers();
    GAP_LOG_INFO("servo for %s (%d joints) on %s", robot.name().c_str(), robot.num_joints(),
                 node.url().c_str());
    int failures = 0;
    while (!gap::stop_requested()) {
      if (node.handle_for(5) < 0) {
        // A signal interrupts the wait (EINTR): that is the stop request, not an error.
        if (gap::stop_requested()) break;
        if (++failures > 100) {
          GAP_LOG_ERROR("LCM handle keeps failing; exiting");
          return 1;
        }
      } else {
        failures = 0;
      }
      servo.poll(gap::monotonic_us());
    }
    GAP_LOG_INFO("stopping: %llu ticks", static_cast<unsigned long long>(servo.core().counters().ticks));
    gap::rt_log_flush();
    return 0;
  });
}
