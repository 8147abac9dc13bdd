#pragma once
/// @file log_digest.hpp
/// A canonical digest of an LCM log, for the tests that prove two runs (or two code paths)
/// wrote the same episode. A lockstep log is deterministic except for fields that measure the
/// wall clock or are random per process start; those are zeroed before hashing:
///   - action_chunk_t.session (random per publisher start, so the servo rejects old sessions);
///   - servo_status_t compute_us_*, period_us_*, overruns (wall-clock timing of the tick);
///   - infer_status_t latency_ms_* (wall-clock inference latency).
/// Everything else (channel, timestamp, every other byte) goes into the hash as logged.

#include <gap/action_chunk_t.hpp>
#include <gap/infer_status_t.hpp>
#include <gap/servo_status_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <vector>

namespace gap::testing {

struct LogDigest {
  uint64_t hash = 1469598103934665603ull;  ///< FNV-1a 64 over every canonical event
  int64_t events = 0;
  std::map<std::string, int64_t> per_channel;
  bool readable = false;
};

namespace log_digest_detail {

inline void fnv(uint64_t* h, const void* data, size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    *h ^= p[i];
    *h *= 1099511628211ull;
  }
}

/// True when `data` starts with the fingerprint of T (LCM encodes it big-endian).
template <typename T>
bool is_type(const void* data, int size) {
  if (size < 8) return false;
  const auto* p = static_cast<const unsigned char*>(data);
  uint64_t f = 0;
  for (int i = 0; i < 8; ++i) f = (f << 8) | p[i];
  return static_cast<int64_t>(f) == T::getHash();
}

template <typename T, typename Zero>
std::vector<uint8_t> canonical(const void* data, int size, Zero zero) {
  T m;
  if (m.decode(data, 0, size) != size) return {};
  zero(&m);
  std::vector<uint8_t> out(static_cast<size_t>(m.getEncodedSize()));
  m.encode(out.data(), 0, static_cast<int>(out.size()));
  return out;
}

inline std::vector<uint8_t> canonical_payload(const void* data, int size) {
  if (is_type<gap::action_chunk_t>(data, size))
    return canonical<gap::action_chunk_t>(data, size, [](gap::action_chunk_t* m) { m->session = 0; });
  if (is_type<gap::servo_status_t>(data, size))
    return canonical<gap::servo_status_t>(data, size, [](gap::servo_status_t* m) {
      m->compute_us_mean = m->compute_us_p99 = m->compute_us_max = 0;
      m->period_us_mean = m->period_us_p99 = m->period_us_max = 0;
      m->overruns = 0;
    });
  if (is_type<gap::infer_status_t>(data, size))
    return canonical<gap::infer_status_t>(data, size, [](gap::infer_status_t* m) {
      m->latency_ms_mean = m->latency_ms_p99 = m->latency_ms_max = 0;
    });
  const auto* p = static_cast<const uint8_t*>(data);
  return std::vector<uint8_t>(p, p + size);
}

}  // namespace log_digest_detail

/// Digest of the log at `path`; readable = false if it cannot be opened.
inline LogDigest log_digest(const std::string& path) {
  LogDigest d;
  lcm::LogFile log(path, "r");
  if (!log.good()) return d;
  d.readable = true;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    const auto payload = log_digest_detail::canonical_payload(ev->data, ev->datalen);
    log_digest_detail::fnv(&d.hash, ev->channel.data(), ev->channel.size());
    log_digest_detail::fnv(&d.hash, &ev->timestamp, sizeof(ev->timestamp));
    log_digest_detail::fnv(&d.hash, payload.data(), payload.size());
    ++d.events;
    ++d.per_channel[ev->channel];
  }
  return d;
}

}  // namespace gap::testing
