#pragma once
/// @file channel_stats.hpp
/// Per-channel traffic statistics for the monitors (gap-top, gap-hz, gap-launch's health
/// lines): message count, rate over a sliding time window, age of the newest message,
/// min / max / mean / standard deviation of the arrival intervals, sequence-gap drops and
/// decode failures. Times are passed in (microseconds, any monotonic clock), so the
/// statistics are tested without waiting. Fixed memory: a ring of arrival times.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace gap::monitor {

/// Arrival-interval statistics over a window.
struct IntervalStats {
  int64_t intervals = 0;  ///< number of intervals (messages in the window minus one)
  double min_s = 0, max_s = 0, mean_s = 0, std_s = 0;
};

class ChannelStats {
 public:
  /// `capacity` arrival times are kept: the window is cut to the newest `capacity` messages
  /// (enough for 10 s at 3 kHz by default).
  explicit ChannelStats(size_t capacity = 32768);

  /// A message arrived at `now_us`. `seq` is its sequence number if it has one (every gap
  /// type does): a forward jump of k > 1 counts k - 1 drops; a step back or a jump of more
  /// than kMaxSeqGap is a publisher restart (or a second publisher) and counts as a reset.
  void on_message(int64_t now_us, bool has_seq, int64_t seq) noexcept;
  /// A message with a known fingerprint that did not decode (counted beside on_message).
  void on_decode_failure() noexcept { ++decode_failures_; }

  int64_t count() const noexcept { return count_; }
  int64_t drops() const noexcept { return drops_; }
  int64_t seq_resets() const noexcept { return seq_resets_; }
  int64_t decode_failures() const noexcept { return decode_failures_; }
  int64_t first_us() const noexcept { return first_us_; }
  int64_t last_us() const noexcept { return last_us_; }

  /// Messages with arrival time in (now - window, now].
  int64_t count_in_window(int64_t now_us, double window_s) const noexcept;
  /// Messages per second over (now - window, now], the window cut to `since_us` (when the
  /// listener started) while it is younger than the window, and to the oldest kept arrival
  /// when the ring is full. 0 when nothing arrived in it.
  double rate_hz(int64_t now_us, double window_s, int64_t since_us) const noexcept;
  /// Seconds since the newest message; negative when nothing arrived yet.
  double age_s(int64_t now_us) const noexcept;
  /// Intervals between consecutive arrivals inside (now - window, now].
  IntervalStats intervals(int64_t now_us, double window_s) const noexcept;

  static constexpr int64_t kMaxSeqGap = 100000;

 private:
  /// Arrival time of the i-th newest kept message (0 = newest).
  int64_t newest(size_t i) const noexcept { return ring_[(head_ + ring_.size() - 1 - i) % ring_.size()]; }
  size_t kept() const noexcept { return count_ < static_cast<int64_t>(ring_.size()) ? static_cast<size_t>(count_) : ring_.size(); }

  std::vector<int64_t> ring_;
  size_t head_ = 0;  ///< next slot to write
  int64_t count_ = 0, drops_ = 0, seq_resets_ = 0, decode_failures_ = 0;
  int64_t first_us_ = 0, last_us_ = 0;
  bool have_seq_ = false;
  int64_t last_seq_ = 0;
};

}  // namespace gap::monitor
