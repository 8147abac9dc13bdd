#pragma once
/// @file lcm_node.hpp
/// LCM plumbing shared by every process: URL resolution, keep-latest and bounded-queue
/// subscriptions that count drops and decode failures, and publishers that encode into a
/// reused buffer (LCM's own templated publish allocates per message).
///
/// Threading model: a subscription's state is touched only by the thread that calls
/// LcmNode::handle*() (as in Drake's LCM systems). Event-driven nodes (gap-servo) do all
/// their work in that thread; consumers on other threads need their own hand-off (as
/// gap-infer's worker does).
///
/// Authenticated channels (docs/auth.md): when the node has an auth::Context ($GAP_AUTH, as
/// gap-launch sets from a launch file's [auth] table), publishers of a protected channel
/// append a MAC trailer and subscriptions verify it before decoding; rejected messages are
/// counted (SubscriptionCounters::auth_rejected, AUTH_STATUS) and never reach the node.

#include <gap/estop_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"

namespace gap::auth {
class Context;
class Signer;
class Verifier;
}  // namespace gap::auth

namespace gap {

/// Default URL: multicast on this host only, with a receive buffer large enough for images
/// (PLATFORM.md: with default buffers most 640x480 frames are lost).
inline constexpr const char* kDefaultLcmUrl =
    "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608";

/// The URL a process uses: `cli_url` if not empty, else $LCM_DEFAULT_URL, else kDefaultLcmUrl.
std::string resolve_lcm_url(const std::string& cli_url);

/// Thrown when LCM cannot be initialised for a URL.
class LcmError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Counters of one subscription. All totals since start.
struct SubscriptionCounters {
  uint64_t received = 0;         ///< messages delivered by LCM
  uint64_t decoded = 0;          ///< messages that decoded
  uint64_t decode_failures = 0;  ///< garbage, truncated or foreign-type payloads
  uint64_t dropped = 0;          ///< decoded but replaced (keep-latest) or evicted (queue) unread
  uint64_t auth_rejected = 0;    ///< protected channel: no valid MAC, replayed or sender not allowed
};

/// Owns one lcm::LCM instance. All nodes of one process share it (memq:// delivers only
/// within one instance).
class LcmNode {
 public:
  /// Authentication from $GAP_AUTH / $GAP_AUTH_SENDER (off when GAP_AUTH is unset).
  /// @throws LcmError if the URL is invalid or the network cannot be set up; ConfigError if
  ///         $GAP_AUTH is malformed or its key file is refused.
  explicit LcmNode(const std::string& url = "");
  /// With the given authentication (nullptr: off), whatever the environment says.
  LcmNode(const std::string& url, std::shared_ptr<auth::Context> auth);
  ~LcmNode();
  LcmNode(const LcmNode&) = delete;
  LcmNode& operator=(const LcmNode&) = delete;

  lcm::LCM& lcm() noexcept { return lcm_; }
  const std::string& url() const noexcept { return url_; }
  /// Handle pending messages, waiting at most timeout_ms for the first.
  /// @return >0 if a message was handled, 0 on timeout, <0 on error.
  int handle_for(int timeout_ms) noexcept;
  /// Handle everything already queued without waiting; returns how many were handled.
  int handle_pending() noexcept;
  /// File descriptor to poll() on.
  int fd() noexcept { return lcm_.getFileno(); }
  /// The node's authentication, nullptr when off. Publishers and subscriptions take it when
  /// they are made.
  const std::shared_ptr<auth::Context>& auth() const noexcept { return auth_; }

 private:
  void start_auth_thread();
  void auth_thread_main();

  std::string url_;
  lcm::LCM lcm_;
  std::shared_ptr<auth::Context> auth_;
  // Key-file reloads (rotation) and AUTH_STATUS, off the handling thread.
  std::thread auth_thread_;
  std::atomic<bool> auth_stop_{false};
};

namespace detail {
/// A subscription's verification: enabled when the node has authentication and the channel
/// is protected. check() is allocation-free and never throws.
class AuthGate {
 public:
  AuthGate(LcmNode& node, const std::string& channel);
  ~AuthGate();
  AuthGate(const AuthGate&) = delete;
  AuthGate& operator=(const AuthGate&) = delete;
  bool enabled() const noexcept { return verifier_ != nullptr; }
  /// 0 if the MAC and the replay checks pass (then *size is the payload's size), else the
  /// rejection (an auth::Verdict).
  int check(const uint8_t* data, size_t* size) noexcept;
  /// An unauthenticated message let through because it is fail-safe (ESTOP engage).
  /// An unsigned ESTOP engage let through: counted as fail-safe, no longer as rejected by `verdict`.
  void count_fail_safe(int verdict) noexcept;
  /// Logs a rejection at most once per second per subscription.
  void report(const std::string& channel, int verdict, RateLimiter& limiter) noexcept;

 private:
  std::unique_ptr<auth::Verifier> verifier_;
  std::shared_ptr<auth::Context> context_;
};

/// A publisher's signing: enabled when the node has authentication and the channel is
/// protected.
class AuthSigner {
 public:
  AuthSigner(LcmNode& node, const std::string& channel);
  ~AuthSigner();
  AuthSigner(const AuthSigner&) = delete;
  AuthSigner& operator=(const AuthSigner&) = delete;
  bool enabled() const noexcept { return signer_ != nullptr; }
  /// Bytes sign() appends (0 when disabled).
  size_t trailer_bytes() const noexcept;
  /// Appends the trailer after buf[0, payload_size). Allocation-free, never throws.
  void sign(uint8_t* buf, size_t payload_size) noexcept;
  /// Signs as another sender id (tests). @throws std::runtime_error if disabled or invalid.
  void set_sender(const std::string& sender);

 private:
  std::unique_ptr<auth::Signer> signer_;
};

/// Messages accepted on a protected channel without a valid MAC because refusing them would
/// be the unsafe choice: an ESTOP engage, from anyone.
template <class T>
bool auth_fail_safe(const T& msg) noexcept {
  if constexpr (std::is_same_v<T, gap::estop_t>) return msg.engage;
  (void)msg;
  return false;
}

/// Logs a decode failure at most once per second per subscription.
void report_decode_failure(const std::string& channel, const char* type_name, int size,
                           RateLimiter& limiter) noexcept;

/// Verifies (when `gate` is enabled) and decodes into *out, counting received / decoded /
/// decode_failures / auth_rejected; false if the message is rejected or does not decode.
template <class T>
bool decode_counted(const lcm::ReceiveBuffer* rbuf, const std::string& channel, T* out,
                    SubscriptionCounters* counters, RateLimiter* limiter, AuthGate* gate = nullptr) {
  ++counters->received;
  const auto* data = static_cast<const uint8_t*>(rbuf->data);
  size_t size = rbuf->data_size;
  if (gate != nullptr && gate->enabled()) {
    const int verdict = gate->check(data, &size);
    if (verdict != 0) {
      // A fail-safe message decodes as it came (a trailer, if any, is ignored by decode()).
      if constexpr (std::is_same_v<T, gap::estop_t>) {
        if (out->decode(data, 0, static_cast<int>(size)) >= 0 && auth_fail_safe(*out)) {
          gate->count_fail_safe(verdict);
          ++counters->decoded;
          return true;
        }
      }
      ++counters->auth_rejected;
      gate->report(channel, verdict, *limiter);
      return false;
    }
  }
  if (out->decode(data, 0, static_cast<int>(size)) < 0) {
    ++counters->decode_failures;
    report_decode_failure(channel, T::getTypeName(), static_cast<int>(size), *limiter);
    return false;
  }
  ++counters->decoded;
  return true;
}
}  // namespace detail

/// Keeps only the newest message of a channel. Decoding reuses the same two message objects,
/// so after the first messages no allocation happens unless a message grows.
template <class T>
class LatestSubscription {
 public:
  /// @param lcm_queue_capacity LCM's own per-subscription queue; keep it large enough that a
  ///        burst is not cut by LCM (which drops the newest when full).
  LatestSubscription(LcmNode& node, std::string channel, const Clock* clock = nullptr,
                     int lcm_queue_capacity = 1000)
      : node_(node), channel_(std::move(channel)), clock_(clock), gate_(node, channel_) {
    sub_ = node_.lcm().subscribe(channel_, &LatestSubscription::on_raw, this);
    if (sub_ != nullptr) sub_->setQueueCapacity(lcm_queue_capacity);
  }
  ~LatestSubscription() {
    if (sub_ != nullptr) node_.lcm().unsubscribe(sub_);
  }
  LatestSubscription(const LatestSubscription&) = delete;
  LatestSubscription& operator=(const LatestSubscription&) = delete;

  /// Called (in the handling thread) after each successful decode, with the new message.
  /// Set before handling starts; calling it does not allocate.
  void on_message(std::function<void(const T&)> callback) { callback_ = std::move(callback); }

  /// Newest message, or nullptr before the first.
  const T* latest() const noexcept { return has_ ? &latest_ : nullptr; }
  /// True if a message arrived since the last take().
  bool fresh() const noexcept { return fresh_; }
  /// Newest message if it is fresh (and marks it read), else nullptr.
  const T* take() noexcept {
    if (!fresh_) return nullptr;
    fresh_ = false;
    return &latest_;
  }
  /// Receive time of the newest message on the node's clock (monotonic by default) [us].
  int64_t receive_time_us() const noexcept { return receive_us_; }
  const SubscriptionCounters& counters() const noexcept { return counters_; }
  const std::string& channel() const noexcept { return channel_; }

 private:
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& /*channel*/) {
    if (!detail::decode_counted(rbuf, channel_, &scratch_, &counters_, &limiter_, &gate_)) return;
    if (fresh_) ++counters_.dropped;
    std::swap(scratch_, latest_);  // vectors swap buffers: no allocation
    has_ = true;
    fresh_ = true;
    receive_us_ = clock_ != nullptr ? clock_->now_us() : monotonic_us();
    if (callback_) callback_(latest_);
  }

  LcmNode& node_;
  std::string channel_;
  const Clock* clock_;
  detail::AuthGate gate_;
  lcm::Subscription* sub_ = nullptr;
  T latest_{};
  T scratch_{};
  bool has_ = false;
  bool fresh_ = false;
  int64_t receive_us_ = 0;
  SubscriptionCounters counters_{};
  RateLimiter limiter_{1000000};
  std::function<void(const T&)> callback_;
};

/// A bounded FIFO of decoded messages; when full, the oldest is evicted and counted as
/// dropped (the opposite of LCM's own queue, which loses the newest).
template <class T>
class QueuedSubscription {
 public:
  QueuedSubscription(LcmNode& node, std::string channel, size_t capacity)
      : node_(node), channel_(std::move(channel)), gate_(node, channel_), ring_(capacity > 0 ? capacity : 1) {
    sub_ = node_.lcm().subscribe(channel_, &QueuedSubscription::on_raw, this);
    if (sub_ != nullptr) sub_->setQueueCapacity(static_cast<int>(ring_.size()) + 100);
  }
  ~QueuedSubscription() {
    if (sub_ != nullptr) node_.lcm().unsubscribe(sub_);
  }
  QueuedSubscription(const QueuedSubscription&) = delete;
  QueuedSubscription& operator=(const QueuedSubscription&) = delete;

  size_t size() const noexcept { return count_; }
  bool empty() const noexcept { return count_ == 0; }
  /// Oldest queued message; undefined if empty().
  const T& front() const noexcept { return ring_[head_]; }
  void pop() noexcept {
    if (count_ == 0) return;
    head_ = (head_ + 1) % ring_.size();
    --count_;
  }
  /// Move the oldest message into *out; false if empty.
  bool pop_into(T* out) {
    if (count_ == 0) return false;
    std::swap(*out, ring_[head_]);
    pop();
    return true;
  }
  const SubscriptionCounters& counters() const noexcept { return counters_; }
  const std::string& channel() const noexcept { return channel_; }

 private:
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& /*channel*/) {
    if (!detail::decode_counted(rbuf, channel_, &scratch_, &counters_, &limiter_, &gate_)) return;
    if (count_ == ring_.size()) {  // evict the oldest
      head_ = (head_ + 1) % ring_.size();
      --count_;
      ++counters_.dropped;
    }
    std::swap(ring_[(head_ + count_) % ring_.size()], scratch_);
    ++count_;
  }

  LcmNode& node_;
  std::string channel_;
  detail::AuthGate gate_;
  lcm::Subscription* sub_ = nullptr;
  std::vector<T> ring_;
  size_t head_ = 0;
  size_t count_ = 0;
  T scratch_{};
  SubscriptionCounters counters_{};
  RateLimiter limiter_{1000000};
};

/// Publishes one message type on one channel, encoding into a reused buffer and stamping
/// consecutive sequence numbers; on a protected channel it appends the MAC trailer.
template <class T>
class Publisher {
 public:
  Publisher(LcmNode& node, std::string channel, size_t reserve_bytes = 4096)
      : node_(node), channel_(std::move(channel)), signer_(node, channel_) {
    buffer_.resize(reserve_bytes + signer_.trailer_bytes());
  }
  /// Sets msg->seq to the next sequence number, encodes and publishes.
  /// @return 0 on success, <0 if LCM failed or the message did not encode.
  int publish(T* msg) {
    msg->seq = next_seq_++;
    return publish_as_is(*msg);
  }
  /// Publishes without touching seq (for relays and replay).
  int publish_as_is(const T& msg) {
    const int size = msg.getEncodedSize();
    if (size < 0) return -1;
    const size_t total = static_cast<size_t>(size) + signer_.trailer_bytes();
    if (buffer_.size() < total) buffer_.resize(total);
    if (msg.encode(buffer_.data(), 0, size) < 0) return -1;
    if (signer_.enabled()) signer_.sign(buffer_.data(), static_cast<size_t>(size));
    return node_.lcm().publish(channel_, buffer_.data(), static_cast<unsigned int>(total));
  }
  int64_t next_seq() const noexcept { return next_seq_; }
  const std::string& channel() const noexcept { return channel_; }
  /// True if this publisher signs (authentication on and the channel protected).
  bool signs() const noexcept { return signer_.enabled(); }
  /// Signs as another sender id than the node's (tests). @throws std::runtime_error
  void sign_as(const std::string& sender) { signer_.set_sender(sender); }

 private:
  LcmNode& node_;
  std::string channel_;
  detail::AuthSigner signer_;
  std::vector<uint8_t> buffer_;
  int64_t next_seq_ = 0;
};

}  // namespace gap
