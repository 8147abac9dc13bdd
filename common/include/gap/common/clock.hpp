#pragma once
/// @file clock.hpp
/// Time in microseconds. Nodes take their notion of "now" from a Clock so that tests and
/// lockstep simulation can inject simulated time.

#include <atomic>
#include <array>
#include <cstdint>

namespace gap {

/// Monotonic time [us] (CLOCK_MONOTONIC). Never jumps; use for durations and deadlines.
int64_t monotonic_us() noexcept;
/// Wall-clock time [us] since the Unix epoch (CLOCK_REALTIME). Use only for stamps people read.
int64_t wall_us() noexcept;
/// Sleep until the given monotonic time [us] (absolute, so periodic loops do not drift).
void sleep_until_monotonic_us(int64_t t_us) noexcept;

/// CPU time [s] (user + system) of this process, all threads; of its waited-for children.
/// Benchmarks print it beside wall time: on a shared machine wall time measures the neighbours.
double process_cpu_seconds() noexcept;
double children_cpu_seconds() noexcept;
/// /proc/loadavg's 1, 5 and 15 minute load averages (-1 each if unreadable).
std::array<double, 3> load_average() noexcept;

/// A source of "now" in microseconds.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual int64_t now_us() const noexcept = 0;
};

/// The process's monotonic clock.
class MonotonicClock final : public Clock {
 public:
  int64_t now_us() const noexcept override { return monotonic_us(); }
};

/// A clock set from outside: simulated time in lockstep, or a test's script. Thread-safe.
class ManualClock final : public Clock {
 public:
  explicit ManualClock(int64_t start_us = 0) noexcept : now_(start_us) {}
  int64_t now_us() const noexcept override { return now_.load(std::memory_order_acquire); }
  void set_us(int64_t t_us) noexcept { now_.store(t_us, std::memory_order_release); }
  void advance_us(int64_t dt_us) noexcept { now_.fetch_add(dt_us, std::memory_order_acq_rel); }

 private:
  std::atomic<int64_t> now_;
};

}  // namespace gap
