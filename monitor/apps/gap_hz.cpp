// gap-hz: the rate of a channel and the spread of its intervals (docs/MONITORING.md).
#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/monitor/tools.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-hz: print the rate of CHANNEL and the min / max / std of its arrival intervals over a\n"
               "sliding window, once per --report seconds. Like `ros2 topic hz`. docs/MONITORING.md",
               "gap-hz"};
  gap::monitor::HzOptions o;
  std::string url;
  app.add_option("channel", o.channel, "Channel name or LCM regex (anchored): one line per matching channel")->required();
  app.add_option("--lcm-url", url, "LCM URL (default: $LCM_DEFAULT_URL, else gap-stack's default)");
  app.add_option("-w,--window", o.window_s, "Window [s]")->check(CLI::Range(0.1, 3600.0))->capture_default_str();
  app.add_option("--report", o.report_s, "Seconds between lines")->check(CLI::Range(0.05, 3600.0))->capture_default_str();
  app.add_option("--duration", o.duration_s, "Exit after N seconds (0: never); exit 1 if nothing arrived")
      ->check(CLI::Range(0.0, 1e7));
  app.add_flag("--json", o.json, "JSON lines instead of text");
  return gap::run_main(app, argc, argv, [&]() -> int {
    o.url = gap::resolve_lcm_url(url);
    return gap::monitor::run_hz(o);
  });
}
