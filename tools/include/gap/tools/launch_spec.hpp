#pragma once
/// @file launch_spec.hpp
/// Launch files: the TOML description of a stack that gap-launch starts on a robot PC.
///
/// ```toml
/// [launch]
/// name = "sim-stack"
/// lcm_url = "udpm://239.255.76.67:7667?ttl=0"   # optional; exported as LCM_DEFAULT_URL
/// log_dir = "logs"                                # optional; per-process output files
/// stop_timeout_s = 3.0                            # optional; per escalation step on shutdown
///
/// [[process]]
/// name = "sim"
/// command = "gap-sim"            # resolved against build/bin, then PATH
/// args = ["--config", "config/sim.toml"]
/// env = { MUJOCO_GL = "osmesa" } # optional
/// restart = "on-failure"         # never | on-failure | always
/// max_restarts = 5               # optional; consecutive restarts before giving up
/// after = []                     # names started before this one
/// ready_channel = "ARM_STATE"    # optional: dependents wait until this channel is heard
/// ready_timeout_s = 30.0         # optional
/// enabled = "${dry_run}"         # optional; false: the process is left out (and out of `after`)
/// ```
///
/// Arguments and includes (docs/LAUNCH.md): `[args]` declares `name = "default"` (or
/// `name = { default = "...", help = "..." }`, no default: required); `${name}` in any string
/// of the file is replaced by its value (`$${` writes `${`); `gap-launch FILE name=value`
/// overrides defaults. `include = ["other.toml"]` or `[[include]] file = ".." args = { .. }`
/// merges other files' processes and [launch] keys (this file's win), paths relative to the
/// including file. `choices = [...]` limits an argument's values; `{ if = "${x}", then = A,
/// else = B }` anywhere in the file (an array splices an array branch; no branch: left out)
/// and as a default (no branch: the argument is required) picks by a true / false value.

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace gap::tools {

/// A launch file problem, naming the file and the key or process.
class LaunchError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class RestartPolicy { kNever, kOnFailure, kAlways };

struct ProcessSpec {
  std::string name;
  std::string command;             ///< as written in the file
  std::vector<std::string> args;
  std::map<std::string, std::string> env;
  RestartPolicy restart = RestartPolicy::kNever;
  int max_restarts = 5;
  std::vector<std::string> after;
  std::string ready_channel;       ///< empty: ready as soon as started
  double ready_timeout_s = 30.0;
};

/// Launch arguments: name -> value (`gap-launch FILE name=value ...`).
using LaunchArgs = std::map<std::string, std::string>;

struct LaunchSpec {
  std::string file;                ///< path it was read from
  std::map<std::string, std::string> arguments;  ///< every declared argument's value (defaults filled in)
  std::string name;
  std::string lcm_url;             ///< empty: inherit the environment's
  std::string log_dir;             ///< empty: no per-process log files
  double stop_timeout_s = 3.0;
  double backoff_initial_s = 0.5;  ///< first restart delay; doubles per consecutive failure
  double backoff_max_s = 10.0;
  double backoff_reset_s = 30.0;   ///< a run this long resets the restart count
  std::vector<ProcessSpec> processes;  ///< in start order (dependencies first)
};

/// Parse and validate a launch file with `args` for its [args]: unknown keys, wrong types,
/// duplicate or unknown names, dependency cycles, out-of-range values, unknown or missing
/// arguments, undeclared ${name}, unreadable or cyclic includes are errors.
/// @throws LaunchError
LaunchSpec load_launch_file(const std::string& path, const LaunchArgs& args = {});
/// The same for text; includes are relative to `source_name`'s folder.
LaunchSpec parse_launch_text(const std::string& text, const std::string& source_name, const LaunchArgs& args = {});

/// `name=value` words (the command line after the file) as arguments.
/// @throws LaunchError for a word without '=' or a name given twice
LaunchArgs parse_launch_args(const std::vector<std::string>& words);

const char* restart_policy_name(RestartPolicy policy) noexcept;

/// Resolve a command: a path containing '/' is used as is; otherwise `bin_dir/command` if it
/// is executable, else the first match on $PATH. Empty string if not found.
std::string resolve_command(const std::string& command, const std::string& bin_dir);

}  // namespace gap::tools
