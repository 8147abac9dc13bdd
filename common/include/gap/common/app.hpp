#pragma once
/// @file app.hpp
/// The standard command line of every gap-* executable and a main() wrapper that turns
/// errors into exit codes: usage and configuration errors -> 2 (kExitConfigError), runtime
/// failures -> 1 (run_main has the whole contract).

#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <vector>

#include "gap/common/config.hpp"

namespace gap {

/// Options every process accepts.
struct StandardOptions {
  std::string config_file;             ///< --config FILE (TOML)
  std::vector<std::string> overrides;  ///< --set key=value (repeatable)
  std::string lcm_url;                 ///< --lcm-url URL (else $LCM_DEFAULT_URL, else default)
  std::string log_level = "info";      ///< --log-level debug|info|warn|error
  bool print_config = false;           ///< --print-config: print effective config and exit
};

/// Adds --config, --set, --lcm-url, --log-level and --print-config to `app`.
void add_standard_options(CLI::App& app, StandardOptions& options);

/// Loads the schema from the standard options, applies the log level, and handles
/// --print-config (prints and returns false: the caller should exit 0).
/// @throws ConfigError
bool apply_standard_options(const StandardOptions& options, ConfigSchema& schema);

/// Parses the command line with `app`, then runs `body`, and turns every outcome into the
/// exit code of the command-line contract (docs/DEVELOPING.md, "Command-line contract"), with
/// at most one line on stderr ("NAME: reason", the NAME of the selected subcommand where it
/// is a parse error):
///   - `--help` / `-h` anywhere on the line (before a "--" or a prefix command's arguments)
///     prints the usage of the selected (sub)command and returns 0 before `body` runs, so
///     before any work, LCM or file: whatever else is on the line, a bad value or a file
///     that CLI11's validators say does not exist included.
///   - A command-line error (CLI::ParseError: an unknown option, reported as such before a
///     missing required one; a bad value, naming the option; a missing required option)
///     returns 2 (kExitConfigError). `--print-config` on the line makes no option required.
///   - In `body`: ConfigError (a bad configuration file or key, or a named input that does
///     not exist or is not what it must be: require_file() / require_directory() /
///     require_executable()) and CLI::ParseError (a second parse of the flags) return 2;
///     any other std::exception (a runtime failure: a corrupt or truncated input, a disk
///     error, a library error) returns 1. A library's backtrace (libtorch's "Exception
///     raised from ...") is cut and line breaks become "; ", so the reason stays one line.
///   - Otherwise `body`'s return value is the exit code.
/// It also names the app from argv[0]'s basename when it has no name and sets the log tag.
/// Exceptions that are not std::exception are not caught.
int run_main(CLI::App& app, int argc, char** argv, const std::function<int()>& body);

/// Named inputs. A path given on the command line (or in a configuration key) that does not
/// exist, or is not what it must be, is a usage error: these throw ConfigError naming
/// `option` (e.g. "--data") and the path, so run_main exits 2 with one line. Call them
/// before the run writes anything. What is wrong inside an input that is there (a corrupt
/// manifest, a truncated log) is a runtime failure (exit 1) found by whoever reads it.
/// @throws ConfigError
void require_file(const std::string& option, const std::string& path);
/// `path` must be a directory; with `must_contain`, that entry must be in it too (e.g. a
/// dataset's "manifest.json": a directory without one is not a dataset, a usage error).
/// @throws ConfigError
void require_directory(const std::string& option, const std::string& path, const std::string& must_contain = "");
/// `program` must be runnable: a name with a '/' an executable file, a bare name one in $PATH.
/// @throws ConfigError
void require_executable(const std::string& option, const std::string& program);

/// Install SIGINT/SIGTERM handlers that set a flag instead of killing the process.
void install_stop_signal_handlers() noexcept;
/// True once SIGINT or SIGTERM was received (or request_stop() was called).
bool stop_requested() noexcept;
void request_stop() noexcept;

}  // namespace gap
