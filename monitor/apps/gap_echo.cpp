// gap-echo: print the messages of a channel, decoded (docs/MONITORING.md).
#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/monitor/tools.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-echo: print each message on CHANNEL decoded (any gap type, by fingerprint), as one\n"
               "JSON line (default) or readable text. Like `ros2 topic echo`. docs/MONITORING.md",
               "gap-echo"};
  gap::monitor::EchoOptions o;
  std::string url;
  app.add_option("channel", o.channel, "Channel name or LCM regex (anchored), e.g. SERVO_STATUS or \"CAMERA_.*\"")->required();
  app.add_option("--lcm-url", url, "LCM URL (default: $LCM_DEFAULT_URL, else gap-stack's default)");
  app.add_option("-n,--count", o.count, "Exit after N messages (0: never)")->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  app.add_option("--duration", o.duration_s, "Exit after N seconds (0: never); exit 1 if fewer than -n arrived")
      ->check(CLI::Range(0.0, 1e7));
  app.add_flag("--text", o.text, "Readable text (field: value) instead of JSON lines");
  return gap::run_main(app, argc, argv, [&]() -> int {
    o.url = gap::resolve_lcm_url(url);
    return gap::monitor::run_echo(o);
  });
}
