// gap-log-digest: the canonical digest of LCM logs (log_digest.hpp), one line per log, so a
// refactor of a lockstep path can be checked against logs recorded before it
// (docs/DEVELOPING.md, "Changing a lockstep path").
#include <cstdio>
#include <cstring>
#include <string>

#include "log_digest.hpp"

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::printf(
        "Usage: gap-log-digest LOG...\n"
        "Prints `<digest> <events> <path>` for each LCM log: an FNV-1a hash over channel, timestamp\n"
        "and payload of every event, with the wall-clock and per-process-random fields zeroed\n"
        "(action_chunk_t.session, servo_status_t compute/period/overruns, infer_status_t latency).\n"
        "Two lockstep runs with the same seeds print the same line.\n");
    return argc < 2 ? 2 : 0;
  }
  for (int i = 1; i < argc; ++i) {
    if (argv[i][0] == '-') {  // it takes no options: a typo, not a log to report unreadable
      std::fprintf(stderr, "gap-log-digest: unknown option %s (gap-log-digest --help for usage)\n", argv[i]);
      return 2;
    }
  }
  int rc = 0;
  for (int i = 1; i < argc; ++i) {
    const auto d = gap::testing::log_digest(argv[i]);
    if (!d.readable) {
      std::fprintf(stderr, "gap-log-digest: cannot read %s\n", argv[i]);
      rc = 1;
      continue;
    }
    std::printf("%016llx %lld %s\n", static_cast<unsigned long long>(d.hash), static_cast<long long>(d.events),
                argv[i]);
  }
  return rc;
}
