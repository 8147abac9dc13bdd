#pragma once
/// @file schedule.hpp
/// The chaos schedule of gap-soak: a list of faults drawn from one seed, so that a run's
/// faults (kinds, targets, durations, flood contents) are reproducible; only their wall-clock
/// placement depends on how fast the stack recovers, since each fault waits for a healthy stack.

#include <cstdint>
#include <string>
#include <vector>

namespace gap::soak {

/// splitmix64: a small generator whose sequence is the same on every platform and library
/// (std::uniform_*_distribution are implementation-defined).
class Rng {
 public:
  explicit Rng(uint64_t seed) noexcept : state_(seed) {}
  uint64_t next() noexcept {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  /// Uniform in [0, 1).
  double uniform() noexcept { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) noexcept { return lo + (hi - lo) * uniform(); }
  /// Uniform integer in [0, n), n > 0.
  uint64_t below(uint64_t n) noexcept { return next() % n; }

 private:
  uint64_t state_;
};

enum class FaultKind { kKill, kTerm, kFreeze, kFlood, kHog };
const char* fault_kind_name(FaultKind kind) noexcept;

struct Fault {
  FaultKind kind = FaultKind::kKill;
  std::string target;       ///< process name (kill, term, freeze); empty otherwise
  double duration_s = 0.0;  ///< freeze, flood, hog
  double gap_s = 0.0;       ///< quiet time on a healthy stack before this fault
  int rate_hz = 0;          ///< flood: messages per second (all channels together)
  int threads = 0;          ///< hog: busy threads
  uint64_t seed = 0;        ///< flood: seed of its messages
};

struct ScheduleOptions {
  uint64_t seed = 1;
  int faults = 100;                           ///< length of the schedule
  std::vector<std::string> processes;         ///< kill / term / freeze targets
  double min_gap_s = 2.0, max_gap_s = 6.0;
  double max_freeze_s = 3.0;
  double max_flood_s = 6.0;
  int flood_rate_hz = 1000;
  double max_hog_s = 8.0;
  int hog_threads = 2;
};

/// The first `options.faults` faults of the seed's schedule (a prefix of a longer one).
std::vector<Fault> make_schedule(const ScheduleOptions& options);

/// One line, e.g. "kill servo after 3.2 s", "flood 1000/s for 4.1 s (seed ...)".
std::string describe(const Fault& fault);

}  // namespace gap::soak
