#pragma once
/// @file tools.hpp
/// The bodies of gap-top, gap-echo and gap-hz (thin mains in monitor/apps/). Each listens on
/// one LCM URL until SIGINT / SIGTERM, its count or its duration. docs/MONITORING.md.

#include <cstdint>
#include <string>

namespace gap::monitor {

struct TopOptions {
  std::string url;              ///< resolved LCM URL
  double window_s = 5.0;        ///< rate window
  double refresh_hz = 4.0;      ///< dashboard redraws per second
  double duration_s = 0.0;      ///< live: stop after this long (0: until q / Ctrl-C); --once: how long to listen
  bool once = false;            ///< listen for duration_s (default 3 s), print once, exit
  bool json = false;            ///< with once: one JSON document
  bool color = true;            ///< ANSI colours (off when stdout is not a terminal)
  double arm_state_stale_ms = 100.0;
};
/// @return 0; with `once`, 1 when nothing was heard.
int run_top(const TopOptions& options);

struct EchoOptions {
  std::string url;
  std::string channel;          ///< an LCM channel regex (anchored), e.g. ARM_STATE or "CAMERA_.*"
  int64_t count = 0;            ///< stop after this many messages (0: never)
  double duration_s = 0.0;      ///< stop after this long (0: never)
  bool text = false;            ///< readable text instead of JSON lines
};
/// @return 0 once `count` messages were printed or it was stopped; 1 when a duration ended
///         with fewer than `count` (or, without a count, no) messages.
int run_echo(const EchoOptions& options);

struct HzOptions {
  std::string url;
  std::string channel;          ///< an LCM channel regex (anchored); one line per matching channel
  double window_s = 10.0;       ///< statistics over the last window_s seconds
  double report_s = 1.0;        ///< a line per channel this often
  double duration_s = 0.0;      ///< stop after this long (0: never)
  bool json = false;            ///< JSON lines instead of text
};
/// @return 0; 1 when a duration ended without a message.
int run_hz(const HzOptions& options);

}  // namespace gap::monitor
