// gap-top: a terminal dashboard of the bus (docs/MONITORING.md).
#include <unistd.h>

#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/monitor/tools.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-top: listen on the bus and show, per channel, rate, age, drops and decode failures\n"
               "(any gap type, decoded by fingerprint), and per process its state, faults and counters\n"
               "(SERVO_STATUS, DRIVER_STATUS, INFER_STATUS, SIM_TASK, CAMERA_STATUS, EPISODE, ESTOP; AUTH_STATUS:\n"
               "signed / verified / rejected messages per process, red while rejections grow);\n"
               "unhealthy rows in red / yellow. Works over SSH. q or Ctrl-C quits. docs/MONITORING.md",
               "gap-top"};
  gap::monitor::TopOptions o;
  std::string url;
  bool no_color = false;
  app.add_option("--lcm-url", url, "LCM URL (default: $LCM_DEFAULT_URL, else gap-stack's default)");
  app.add_flag("--once", o.once, "Listen for --duration (default 3 s), print the table once and exit (1: nothing heard)");
  app.add_flag("--json", o.json, "With --once: print one JSON document instead of the table")->needs("--once");
  app.add_option("--duration", o.duration_s, "Live: quit after N seconds (0: never); --once: listen this long")
      ->check(CLI::Range(0.0, 1e7));
  app.add_option("--window", o.window_s, "Rate window [s]")->check(CLI::Range(0.1, 3600.0))->capture_default_str();
  app.add_option("--refresh", o.refresh_hz, "Redraws per second")->check(CLI::Range(0.1, 50.0))->capture_default_str();
  app.add_option("--arm-state-stale-ms", o.arm_state_stale_ms, "The servo is unhealthy when ARM_STATE is older than this")
      ->check(CLI::Range(1.0, 60000.0))->capture_default_str();
  app.add_flag("--no-color", no_color, "No ANSI colours (also when stdout is not a terminal)");
  return gap::run_main(app, argc, argv, [&]() -> int {
    o.url = gap::resolve_lcm_url(url);
    o.color = !no_color && isatty(STDOUT_FILENO) != 0;
    return gap::monitor::run_top(o);
  });
}
