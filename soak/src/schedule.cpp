#include "gap/soak/schedule.hpp"

#include <cstdio>
#include <stdexcept>

namespace gap::soak {

const char* fault_kind_name(FaultKind kind) noexcept {
  switch (kind) {
    case FaultKind::kKill: return "kill";
    case FaultKind::kTerm: return "term";
    case FaultKind::kFreeze: return "freeze";
    case FaultKind::kFlood: return "flood";
    case FaultKind::kHog: return "hog";
  }
  return "?";
}

std::vector<Fault> make_schedule(const ScheduleOptions& o) {
  if (o.processes.empty()) throw std::invalid_argument("make_schedule: no processes to attack");
  Rng rng(o.seed);
  std::vector<Fault> faults;
  faults.reserve(static_cast<size_t>(std::max(0, o.faults)));
  for (int i = 0; i < o.faults; ++i) {
    Fault f;
    // Draw every field for every fault, so that fault i does not depend on the kinds before it.
    const double k = rng.uniform();
    const std::string target = o.processes[rng.below(o.processes.size())];
    const double u = rng.uniform();
    f.gap_s = rng.uniform(o.min_gap_s, o.max_gap_s);
    f.seed = rng.next();
    if (k < 0.30) {
      f.kind = FaultKind::kKill;
    } else if (k < 0.40) {
      f.kind = FaultKind::kTerm;
    } else if (k < 0.65) {
      f.kind = FaultKind::kFreeze;
      f.duration_s = 0.3 + u * (o.max_freeze_s - 0.3);
    } else if (k < 0.90) {
      f.kind = FaultKind::kFlood;
      f.duration_s = 1.0 + u * (o.max_flood_s - 1.0);
      f.rate_hz = o.flood_rate_hz;
    } else {
      f.kind = FaultKind::kHog;
      f.duration_s = 2.0 + u * (o.max_hog_s - 2.0);
      f.threads = o.hog_threads;
    }
    if (f.kind == FaultKind::kKill || f.kind == FaultKind::kTerm || f.kind == FaultKind::kFreeze) f.target = target;
    faults.push_back(f);
  }
  return faults;
}

std::string describe(const Fault& f) {
  char text[160];
  switch (f.kind) {
    case FaultKind::kKill:
    case FaultKind::kTerm:
      std::snprintf(text, sizeof text, "%s %s (SIG%s) after %.1f s", fault_kind_name(f.kind), f.target.c_str(),
                    f.kind == FaultKind::kKill ? "KILL" : "TERM", f.gap_s);
      break;
    case FaultKind::kFreeze:
      std::snprintf(text, sizeof text, "freeze %s (SIGSTOP) for %.2f s after %.1f s", f.target.c_str(), f.duration_s, f.gap_s);
      break;
    case FaultKind::kFlood:
      std::snprintf(text, sizeof text, "flood %d/s for %.1f s after %.1f s (seed %llu)", f.rate_hz, f.duration_s, f.gap_s,
                    static_cast<unsigned long long>(f.seed));
      break;
    case FaultKind::kHog:
      std::snprintf(text, sizeof text, "hog %d threads for %.1f s after %.1f s", f.threads, f.duration_s, f.gap_s);
      break;
  }
  return text;
}

}  // namespace gap::soak
