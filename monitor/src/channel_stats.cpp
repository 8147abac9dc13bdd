#include "gap/monitor/channel_stats.hpp"

#include <algorithm>
#include <cmath>

namespace gap::monitor {

ChannelStats::ChannelStats(size_t capacity) : ring_(std::max<size_t>(capacity, 2), 0) {}

void ChannelStats::on_message(int64_t now_us, bool has_seq, int64_t seq) noexcept {
  if (count_ == 0) first_us_ = now_us;
  last_us_ = now_us;
  ring_[head_] = now_us;
  head_ = (head_ + 1) % ring_.size();
  ++count_;
  if (!has_seq) return;
  if (have_seq_) {
    const int64_t gap = seq - last_seq_;
    if (gap > 1 && gap <= kMaxSeqGap) drops_ += gap - 1;
    else if (gap <= 0 || gap > kMaxSeqGap) ++seq_resets_;
  }
  have_seq_ = true;
  last_seq_ = seq;
}

int64_t ChannelStats::count_in_window(int64_t now_us, double window_s) const noexcept {
  const int64_t from = now_us - static_cast<int64_t>(window_s * 1e6);
  int64_t n = 0;
  const size_t k = kept();
  for (size_t i = 0; i < k; ++i) {
    const int64_t t = newest(i);
    if (t > now_us) continue;  // arrived after `now` (a snapshot of the past)
    if (t <= from) break;
    ++n;
  }
  return n;
}

double ChannelStats::rate_hz(int64_t now_us, double window_s, int64_t since_us) const noexcept {
  const int64_t n = count_in_window(now_us, window_s);
  if (n == 0) return 0.0;
  const int64_t from = now_us - static_cast<int64_t>(window_s * 1e6);
  if (first_us_ > from && first_us_ > since_us && first_us_ <= now_us) {
    // The channel began inside the window: n messages since then are n - 1 intervals, so a
    // channel that starts late is not under-reported (nor one message a huge rate).
    return n >= 2 && now_us > first_us_ ? static_cast<double>(n - 1) / (static_cast<double>(now_us - first_us_) * 1e-6) : 0.0;
  }
  double span_s = std::min(window_s, static_cast<double>(now_us - since_us) * 1e-6);
  if (static_cast<size_t>(n) == ring_.size() && count_ > n) {
    // The ring is full: the window reaches back only to the oldest kept arrival.
    span_s = std::min(span_s, static_cast<double>(now_us - newest(ring_.size() - 1)) * 1e-6);
  }
  return span_s > 0 ? static_cast<double>(n) / span_s : 0.0;
}

double ChannelStats::age_s(int64_t now_us) const noexcept {
  return count_ == 0 ? -1.0 : static_cast<double>(now_us - last_us_) * 1e-6;
}

IntervalStats ChannelStats::intervals(int64_t now_us, double window_s) const noexcept {
  IntervalStats s;
  const int64_t from = now_us - static_cast<int64_t>(window_s * 1e6);
  const size_t k = kept();
  double sum = 0, sum2 = 0;
  int64_t later = -1;
  for (size_t i = 0; i < k; ++i) {
    const int64_t t = newest(i);
    if (t > now_us) continue;
    if (t <= from) break;
    if (later >= 0) {
      const double d = static_cast<double>(later - t) * 1e-6;
      if (s.intervals == 0 || d < s.min_s) s.min_s = d;
      if (s.intervals == 0 || d > s.max_s) s.max_s = d;
      sum += d;
      sum2 += d * d;
      ++s.intervals;
    }
    later = t;
  }
  if (s.intervals > 0) {
    const double n = static_cast<double>(s.intervals);
    s.mean_s = sum / n;
    s.std_s = std::sqrt(std::max(0.0, sum2 / n - s.mean_s * s.mean_s));
  }
  return s;
}

}  // namespace gap::monitor
