#pragma once
/// @file supervisor.hpp
/// Starts the processes of a LaunchSpec in dependency order and supervises them: prefixes
/// and tees their output, restarts with exponential backoff up to a limit, and on stop
/// signals them in reverse order (SIGINT, then SIGTERM, then SIGKILL after timeouts). While
/// the stack runs it can watch the bus and print health lines (SupervisorOptions::health).
/// Children run in their own process group with PR_SET_PDEATHSIG = SIGKILL, so none
/// survives the supervisor, even when it is killed with SIGKILL.

#include <cstdio>
#include <memory>
#include <string>

#include "gap/tools/launch_spec.hpp"

namespace gap::tools {

struct SupervisorOptions {
  std::string bin_dir;        ///< where gap-* executables are looked up first
  FILE* out = stdout;         ///< where prefixed child output and status lines go
  /// Watch the bus (gap::monitor) and print "[health]" lines: a process's state changes both
  /// ways ("servo: BAD (FAULT: STATE_TIMEOUT ...)", then "servo: recovered (TRACKING)") and
  /// each EPISODE outcome.
  bool health = true;
  double health_interval_s = 10.0;  ///< with `health`: a one-line summary this often (0: none)
};

class Supervisor {
 public:
  Supervisor(LaunchSpec spec, SupervisorOptions options);
  ~Supervisor();
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  /// Run until every process has ended, a process that may not restart failed, or SIGINT /
  /// SIGTERM arrives; then stop everything. Installs its own signal handling (signalfd).
  /// @return 0 if all processes ended cleanly or the stack was stopped on request;
  ///         1 if a process failed and was not (or no longer) restarted, or a ready wait timed out.
  int run();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::tools
