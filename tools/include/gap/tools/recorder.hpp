#pragma once
/// @file recorder.hpp
/// gap-record: lcm-logger with gap-stack's URL, receive buffer and file naming, plus a live
/// per-channel summary of what is being recorded.

#include <cstdint>
#include <ctime>
#include <string>
#include <vector>

namespace gap::tools {

struct RecordOptions {
  std::string dir = "logs";
  std::string name = "gap";
  std::string lcm_url;          ///< resolved URL (gap::resolve_lcm_url)
  std::string channels;         ///< regex of channels to record; empty: all
  bool invert_channels = false; ///< record everything that does NOT match `channels`
  double split_mb = 0.0;        ///< > 0: start a new file every split_mb MB
  double report_s = 5.0;        ///< summary interval
  double duration_s = 0.0;      ///< > 0: stop after this long
  bool external_logger = false; ///< run `logger` (lcm-logger) instead of the built-in writer
  std::string logger = "lcm-logger";
};

/// `<dir>/<name>-<YYYY-MM-DD-HH-MM-SS>.lcmlog` for the given local time.
std::string record_file_name(const std::string& dir, const std::string& name, std::time_t when);

/// The lcm-logger command line for these options and file (argv[0] = options.logger).
/// Uses --lcm-url= (lcm-logger rejects -l with a URL) and, with split_mb, -i so that split
/// files get numbered suffixes.
std::vector<std::string> logger_command(const RecordOptions& options, const std::string& file);

/// What a log file holds up to its end, from its event headers alone.
struct LogTail {
  bool opened = false;
  uint64_t events = 0;          ///< complete events from the start
  uint64_t complete_bytes = 0;  ///< where the last complete event ends
  uint64_t tail_bytes = 0;      ///< bytes of a partial (half-written) last event after it
  bool damaged = false;         ///< something other than a partial event follows (left alone)
  bool cut = false;             ///< the partial tail was truncated away
};

/// Walks `path`'s event headers; with `cut_partial_tail`, truncates a half-written last event
/// (a full disk, a killed logger) so that any LCM reader reads the log to its last complete event.
LogTail check_log_tail(const std::string& path, bool cut_partial_tail);

/// Record until SIGINT/SIGTERM (or duration_s), printing a summary every report_s: with the
/// built-in writer (an LCM subscription with a deep queue, liblcm's eventlog format, flushed
/// every 100 ms), or with `external_logger`, lcm-logger as a child.
/// If writing fails (a full disk), cuts the partial last event (check_log_tail)
/// and prints one line saying why and what the log holds.
/// @return 0 on a clean stop, 1 when writing failed (lcm-logger's exit status with
/// external_logger); 2 if `dir` cannot be written to.
int run_recorder(const RecordOptions& options);

}  // namespace gap::tools
