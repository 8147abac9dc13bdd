#include "gap/common/lcm_node.hpp"

#include <gap/auth_status_t.hpp>

#include <chrono>
#include <cstdlib>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/config.hpp"

namespace gap {

std::string resolve_lcm_url(const std::string& cli_url) {
  if (!cli_url.empty()) return cli_url;
  const char* env = std::getenv("LCM_DEFAULT_URL");
  if (env != nullptr && env[0] != '\0') return env;
  return kDefaultLcmUrl;
}

namespace {
std::shared_ptr<auth::Context> auth_from_env() {
  try {
    return auth::Context::from_env();
  } catch (const auth::AuthError& e) {
    throw ConfigError(auth::kPolicyEnv, "", e.what());
  }
}
}  // namespace

LcmNode::LcmNode(const std::string& url) : LcmNode(url, auth_from_env()) {}

LcmNode::LcmNode(const std::string& url, std::shared_ptr<auth::Context> auth)
    : url_(resolve_lcm_url(url)), lcm_(url_), auth_(std::move(auth)) {
  if (!lcm_.good()) throw LcmError("cannot initialise LCM with URL '" + url_ + "'");
  if (auth_ != nullptr) start_auth_thread();
}

LcmNode::~LcmNode() {
  auth_stop_.store(true);
  if (auth_thread_.joinable()) auth_thread_.join();
}

void LcmNode::start_auth_thread() {
  GAP_LOG_INFO("auth: on as '%s', key id %u from %s; %zu protected channels", auth_->sender().c_str(),
               auth_->keys().current_id(), auth_->keys().path().c_str(), auth_->policy().channels.size());
  auth_thread_ = std::thread([this] { auth_thread_main(); });
}

// Reloads the key file when it changes (rotation without a restart) and publishes
// AUTH_STATUS; the handling thread, real-time or not, never touches a file.
void LcmNode::auth_thread_main() {
  const auth::Policy& policy = auth_->policy();
  auth::KeyRing& keys = auth_->keys();
  Publisher<gap::auth_status_t> status_pub(*this, channels::kAuthStatus);
  gap::auth_status_t st;
  st.sender = auth_->sender();
  const int64_t step_us = std::min<int64_t>(policy.reload_us, policy.status_us > 0 ? policy.status_us : policy.reload_us);
  int64_t next_reload = monotonic_us() + policy.reload_us, next_status = monotonic_us();
  uint64_t failures_seen = 0;
  while (!auth_stop_.load()) {
    const int64_t now = monotonic_us();
    if (now >= next_reload) {
      next_reload = now + policy.reload_us;
      if (keys.poll(now)) GAP_LOG_INFO("auth: key file changed: signing with key id %u now", keys.current_id());
      if (keys.reload_failures() != failures_seen) {
        failures_seen = keys.reload_failures();
        GAP_LOG_WARN("auth: %s; keeping key id %u", keys.last_error().c_str(), keys.current_id());
      }
    }
    if (policy.status_us > 0 && now >= next_status) {
      next_status = now + policy.status_us;
      const auth::Stats& s = auth_->stats();
      auto v = [&](auth::Verdict x) {
        return static_cast<int64_t>(s.verdicts[static_cast<size_t>(x)].load(std::memory_order_relaxed));
      };
      st.utime = auth::wall_clock_us();
      st.key_id = static_cast<int32_t>(keys.current_id());
      st.key_reloads = static_cast<int64_t>(keys.reloads());
      st.key_reload_failures = static_cast<int64_t>(keys.reload_failures());
      st.messages_signed = static_cast<int64_t>(s.messages_signed.load(std::memory_order_relaxed));
      st.messages_verified = v(auth::Verdict::kOk);
      st.fail_safe_accepted = static_cast<int64_t>(s.fail_safe_accepted.load(std::memory_order_relaxed));
      st.rejected_unsigned = v(auth::Verdict::kUnsigned);
      st.rejected_bad_mac = v(auth::Verdict::kBadMac);
      st.rejected_unknown_key = v(auth::Verdict::kUnknownKey);
      st.rejected_replay = v(auth::Verdict::kReplay);
      st.rejected_stale = v(auth::Verdict::kStale);
      st.rejected_sender = v(auth::Verdict::kSenderDenied);
      st.rejected = static_cast<int64_t>(s.rejected());
      status_pub.publish(&st);
    }
    std::this_thread::sleep_for(std::chrono::microseconds(std::min<int64_t>(step_us, 50000)));
  }
}

int LcmNode::handle_for(int timeout_ms) noexcept {
  const int r = lcm_.handleTimeout(timeout_ms);
  if (r <= 0) return r;
  handle_pending();
  return r;
}

int LcmNode::handle_pending() noexcept {
  int n = 0;
  while (lcm_.handleTimeout(0) > 0) ++n;
  return n;
}

namespace detail {

AuthGate::AuthGate(LcmNode& node, const std::string& channel) : context_(node.auth()) {
  if (context_ == nullptr) return;
  if (const auth::ChannelRule* rule = context_->policy().find(channel))
    verifier_ = std::make_unique<auth::Verifier>(context_, *rule);
}

AuthGate::~AuthGate() = default;

int AuthGate::check(const uint8_t* data, size_t* size) noexcept {
  size_t payload = *size;
  const auth::Verdict v = verifier_->verify(data, *size, &payload);
  if (v != auth::Verdict::kOk) return static_cast<int>(v);
  *size = payload;
  return 0;
}

void AuthGate::count_fail_safe(int verdict) noexcept {
  // verify() counted the verdict; an engage that goes through is not a rejection.
  auth::Stats& s = context_->stats();
  s.verdicts[static_cast<size_t>(verdict)].fetch_sub(1, std::memory_order_relaxed);
  s.fail_safe_accepted.fetch_add(1, std::memory_order_relaxed);
}

void AuthGate::report(const std::string& channel, int verdict, RateLimiter& limiter) noexcept {
  uint64_t suppressed = 0;
  if (!limiter.allow(monotonic_us(), &suppressed)) return;
  rt_log(LogLevel::kWarn, "%s: rejected a message: %s (%llu more suppressed)", channel.c_str(),
         auth::to_string(static_cast<auth::Verdict>(verdict)), static_cast<unsigned long long>(suppressed));
}

AuthSigner::AuthSigner(LcmNode& node, const std::string& channel) {
  const auto& ctx = node.auth();
  if (ctx != nullptr && ctx->policy().find(channel) != nullptr) signer_ = std::make_unique<auth::Signer>(ctx, channel);
}

AuthSigner::~AuthSigner() = default;

size_t AuthSigner::trailer_bytes() const noexcept { return signer_ != nullptr ? auth::kTrailerBytes : 0; }

void AuthSigner::sign(uint8_t* buf, size_t payload_size) noexcept { signer_->sign(buf, payload_size); }

void AuthSigner::set_sender(const std::string& sender) {
  if (signer_ == nullptr) throw std::runtime_error("this publisher does not sign");
  signer_->set_sender(sender);
}

void report_decode_failure(const std::string& channel, const char* type_name, int size,
                           RateLimiter& limiter) noexcept {
  uint64_t suppressed = 0;
  if (!limiter.allow(monotonic_us(), &suppressed)) return;
  // rt_log: decode failures can happen inside a real-time handler.
  rt_log(LogLevel::kWarn, "%s: dropped a %d-byte message that does not decode as %s (%llu more suppressed)",
         channel.c_str(), size, type_name, static_cast<unsigned long long>(suppressed));
}
}  // namespace detail

}  // namespace gap
