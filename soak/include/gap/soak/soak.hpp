#pragma once
/// @file soak.hpp
/// gap-soak: a live simulated stack (gap-sim realtime, gap-servo, gap-expert, gap-record under
/// gap-launch) run for a while under a seeded, bounded chaos schedule (kills, SIGTERM, freezes,
/// floods of hostile messages, CPU hogs), checked from outside by an independent listener and
/// after the run (orphans, logs). docs/soak.md describes what is injected and checked.

#include <cstdint>
#include <string>

#include "gap/soak/monitor.hpp"
#include "gap/soak/schedule.hpp"

namespace gap::soak {

struct SoakOptions {
  double duration_s = 120.0;       ///< whole run, start-up and shutdown excluded
  uint64_t seed = 1;
  int max_faults = 1000;           ///< bound on the faults injected
  std::string out_dir;             ///< launch file, logs, recordings, report.json (required)
  std::string lcm_url;             ///< empty: a udpm port of this process's own
  std::string bin_dir;             ///< gap-launch and the stack's executables; empty: this executable's dir
  std::string source_dir;          ///< repository root (config/, robots/)
  bool cameras = false;            ///< gap-sim renders and publishes its cameras (heavy on 2 cores)
  double recovery_timeout_s = 90;  ///< a stack not healthy this long after a fault is a violation
  double quiet_tail_s = 5.0;       ///< no faults in the last seconds of the run
  bool kill_launch_at_end = false; ///< end with SIGKILL to gap-launch instead of SIGINT (orphan test)
  ScheduleOptions schedule;        ///< seed and faults are overwritten from the fields above
  RestParams rest;
};

/// The schedule a run with these options draws (for --print-schedule).
std::vector<Fault> soak_schedule(const SoakOptions& options);

/// Runs the soak; writes <out_dir>/report.json and prints a summary.
/// @return 0 without violations, 1 with any, 2 for bad options.
int run_soak(const SoakOptions& options);

}  // namespace gap::soak
