// gap-record: record LCM traffic into standard lcm-logger files.
#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/tools/recorder.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-record: record LCM traffic with gap-stack's LCM URL and receive buffer into\n"
               "<dir>/<name>-<date>.lcmlog (lcm-logger's format), and print what is being recorded. The files\n"
               "are plain LCM logs: lcm-logplayer, lcm::LogFile and gap-train read them.",
               "gap-record"};
  gap::tools::RecordOptions o;
  std::string url;
  app.add_option("--dir", o.dir, "Directory for the log files")->capture_default_str();
  app.add_option("--name", o.name, "File name prefix")->capture_default_str();
  app.add_option("--lcm-url", url, "LCM URL (default: $LCM_DEFAULT_URL, else gap-stack's default)");
  app.add_option("--channels", o.channels, "Only record channels matching this regex (default: all)");
  app.add_flag("--invert-channels", o.invert_channels, "Record every channel NOT matching --channels");
  app.add_option("--split-mb", o.split_mb, "Start a new numbered file every N MB (0: never)")
      ->check(CLI::Range(0.0, 1e6));
  app.add_option("--report-s", o.report_s, "Print a per-channel summary every N seconds (0: only at the end)")
      ->check(CLI::Range(0.0, 3600.0))->capture_default_str();
  app.add_option("--duration-s", o.duration_s, "Stop after N seconds (0: until SIGINT/SIGTERM)")
      ->check(CLI::Range(0.0, 1e7));
  app.add_flag("--external-logger", o.external_logger,
               "Run lcm-logger as a child instead of the built-in writer (lcm-logger keeps LCM's default\n"
               "queue of 30 messages and loses bursts)");
  app.add_option("--logger", o.logger, "lcm-logger executable (with --external-logger)")->capture_default_str();
  return gap::run_main(app, argc, argv, [&]() -> int {
    o.lcm_url = gap::resolve_lcm_url(url);
    if (o.external_logger) gap::require_executable("--logger", o.logger);  // exit 2, not the child's 127
    return gap::tools::run_recorder(o);
  });
}
