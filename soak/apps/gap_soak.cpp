// gap-soak: a live simulated stack under a seeded chaos schedule, checked from outside.
#include <cstdio>

#include "gap/common/app.hpp"
#include "gap/soak/soak.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-soak: run gap-sim (realtime) + gap-servo + gap-expert + gap-record under gap-launch for\n"
               "--duration-s while a seeded chaos schedule kills (SIGKILL / SIGTERM, gap-launch restarts),\n"
               "freezes (SIGSTOP / SIGCONT), floods channels with hostile messages and hogs the CPU; an\n"
               "independent listener checks every ARM_COMMAND against the robot's limits and the arm at rest\n"
               "after its command source dies; after the run: orphans, the recordings (readable, recorded ==\n"
               "published by seq). Writes <out>/report.json; exit 1 on any violation. docs/soak.md.",
               "gap-soak"};
  gap::soak::SoakOptions o;
  o.source_dir = GAP_SOAK_SOURCE_DIR;
  bool print_schedule = false;
  app.add_option("--out", o.out_dir, "Output directory (launch file, logs, recordings, report.json)");
  app.add_option("--duration-s", o.duration_s, "Length of the run")->check(CLI::Range(10.0, 1e6))->capture_default_str();
  app.add_option("--seed", o.seed, "Seed of the chaos schedule")->capture_default_str();
  app.add_option("--max-faults", o.max_faults, "At most this many faults")->check(CLI::Range(0, 100000))->capture_default_str();
  app.add_option("--lcm-url", o.lcm_url, "LCM URL of the stack (default: a udpm port of this process's own)");
  app.add_option("--bin-dir", o.bin_dir, "Where gap-launch and the stack's executables are (default: beside gap-soak)");
  app.add_option("--source-dir", o.source_dir, "Repository root (config/, robots/)")->capture_default_str();
  app.add_flag("--cameras", o.cameras, "Let gap-sim render its cameras (heavy on 2 cores)");
  app.add_option("--min-gap-s", o.schedule.min_gap_s, "Shortest quiet time before a fault")->check(CLI::Range(0.0, 3600.0))->capture_default_str();
  app.add_option("--max-gap-s", o.schedule.max_gap_s, "Longest quiet time before a fault")->check(CLI::Range(0.0, 3600.0))->capture_default_str();
  app.add_option("--flood-rate", o.schedule.flood_rate_hz, "Hostile messages per second during a flood")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--hog-threads", o.schedule.hog_threads, "Busy threads during a CPU hog")->check(CLI::Range(1, 64))->capture_default_str();
  app.add_option("--recovery-timeout-s", o.recovery_timeout_s, "A stack not healthy this long after a fault is a violation")
      ->check(CLI::Range(5.0, 3600.0))->capture_default_str();
  app.add_flag("--kill-launch-at-end", o.kill_launch_at_end, "End with SIGKILL to gap-launch instead of SIGINT");
  app.add_flag("--print-schedule", print_schedule, "Print the seed's schedule and exit");
  return gap::run_main(app, argc, argv, [&]() -> int {
    if (o.schedule.min_gap_s > o.schedule.max_gap_s) {
      std::fprintf(stderr, "gap-soak: --min-gap-s must not exceed --max-gap-s\n");
      return 2;
    }
    if (print_schedule) {
      for (const auto& f : gap::soak::soak_schedule(o)) std::printf("%s\n", gap::soak::describe(f).c_str());
      return 0;
    }
    if (o.out_dir.empty()) {
      std::fprintf(stderr, "gap-soak: --out DIR is required\n");
      return 2;
    }
    gap::install_stop_signal_handlers();
    return gap::soak::run_soak(o);
  });
}
