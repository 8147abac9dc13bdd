#include "gap/auth/auth.hpp"

#include <sodium.h>
#include <sys/stat.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <sstream>

extern char* program_invocation_short_name;  // glibc

namespace gap::auth {

namespace {

// Domain separation: a MAC for this format cannot be mistaken for another use of the key.
constexpr char kDomain[] = "gap-stack auth v1";

void put_u32(uint8_t* p, uint32_t v) noexcept {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
void put_u64(uint8_t* p, uint64_t v) noexcept {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
uint32_t get_u32(const uint8_t* p) noexcept {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
uint64_t get_u64(const uint8_t* p) noexcept {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

std::array<char, kSenderBytes> pack_sender(const std::string& s) noexcept {
  std::array<char, kSenderBytes> out{};
  std::memcpy(out.data(), s.data(), std::min(s.size(), kMaxSenderLength));
  return out;
}

int64_t parse_ms(const std::string& item, const std::string& value, int64_t min_ms, int64_t max_ms) {
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(value.c_str(), &end, 10);
  if (value.empty() || *end != '\0' || errno != 0 || v < min_ms || v > max_ms)
    throw AuthError("auth policy: " + item + " = '" + value + "' must be an integer in [" +
                    std::to_string(min_ms) + ", " + std::to_string(max_ms) + "] ms");
  return static_cast<int64_t>(v) * 1000;
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::istringstream in(s);
  while (std::getline(in, cur, sep)) out.push_back(cur);
  return out;
}

bool valid_channel_name(const std::string& c) noexcept {
  if (c.empty() || c.size() > 63) return false;
  return std::all_of(c.begin(), c.end(), [](char ch) {
    return (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_' ||
           ch == '-' || ch == '.';
  });
}

}  // namespace

bool valid_sender_id(const std::string& id) noexcept {
  if (id.empty() || id.size() > kMaxSenderLength) return false;
  return std::all_of(id.begin(), id.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
           c == '.';
  });
}

int64_t wall_clock_us() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000 + ts.tv_nsec / 1000;
}

const char* to_string(Verdict v) noexcept {
  switch (v) {
    case Verdict::kOk: return "ok";
    case Verdict::kUnsigned: return "unsigned";
    case Verdict::kBadMac: return "bad MAC";
    case Verdict::kUnknownKey: return "unknown key id";
    case Verdict::kReplay: return "replayed counter";
    case Verdict::kStale: return "outside the time window";
    case Verdict::kSenderDenied: return "sender not allowed";
  }
  return "?";
}

uint64_t Stats::rejected() const noexcept {
  uint64_t n = 0;
  for (size_t i = 1; i < verdicts.size(); ++i) n += verdicts[i].load(std::memory_order_relaxed);
  return n;
}

// ---- policy -------------------------------------------------------------------------------

const std::vector<std::string>& Policy::required_channels() {
  static const std::vector<std::string> channels = {"ESTOP", "ARM_COMMAND", "POLICY_ACTION", "SIM_CONTROL"};
  return channels;
}

const ChannelRule* Policy::find(const std::string& channel) const noexcept {
  for (const auto& r : channels)
    if (r.channel == channel) return &r;
  return nullptr;
}

std::string Policy::to_string() const {
  std::ostringstream os;
  os << "key_file=" << key_file << ";window_ms=" << window_us / 1000 << ";grace_ms=" << grace_us / 1000
     << ";reload_ms=" << reload_us / 1000 << ";status_ms=" << status_us / 1000;
  for (const auto& r : channels) {
    os << ";channel." << r.channel << "=";
    for (size_t i = 0; i < r.senders.size(); ++i) os << (i > 0 ? "," : "") << r.senders[i];
  }
  return os.str();
}

Policy Policy::parse(const std::string& text) {
  Policy p;
  for (const std::string& item : split(text, ';')) {
    if (item.empty()) continue;
    const size_t eq = item.find('=');
    if (eq == std::string::npos) throw AuthError("auth policy: '" + item + "' is not key=value");
    const std::string key = item.substr(0, eq), value = item.substr(eq + 1);
    if (key == "key_file") {
      if (value.empty() || value[0] != '/') throw AuthError("auth policy: key_file must be an absolute path");
      p.key_file = value;
    } else if (key == "window_ms") {
      p.window_us = parse_ms(key, value, 1, 3600000);
    } else if (key == "grace_ms") {
      p.grace_us = parse_ms(key, value, 0, 86400000);
    } else if (key == "reload_ms") {
      p.reload_us = parse_ms(key, value, 10, 60000);
    } else if (key == "status_ms") {
      p.status_us = parse_ms(key, value, 0, 3600000);
    } else if (key.rfind("channel.", 0) == 0) {
      ChannelRule r;
      r.channel = key.substr(8);
      if (!valid_channel_name(r.channel)) throw AuthError("auth policy: '" + r.channel + "' is not a channel name");
      if (p.find(r.channel) != nullptr) throw AuthError("auth policy: channel " + r.channel + " given twice");
      for (const std::string& s : split(value, ',')) {
        if (s != "*" && !valid_sender_id(s))
          throw AuthError("auth policy: channel " + r.channel + ": sender '" + s +
                          "' must be '*' or 1-15 characters of A-Z a-z 0-9 _ . -");
        r.senders.push_back(s);
      }
      if (r.senders.empty()) throw AuthError("auth policy: channel " + r.channel + " names no sender (use \"*\")");
      p.channels.push_back(std::move(r));
    } else {
      throw AuthError("auth policy: unknown key '" + key +
                      "' (allowed: key_file, window_ms, grace_ms, reload_ms, status_ms, channel.NAME)");
    }
  }
  if (p.key_file.empty()) throw AuthError("auth policy: key_file is required");
  for (const auto& c : required_channels())
    if (p.find(c) == nullptr) p.channels.push_back({c, {"*"}});
  return p;
}

// ---- keys ---------------------------------------------------------------------------------

KeyRing::KeyRing(std::string path, int64_t grace_us) : path_(std::move(path)), grace_us_(grace_us) {
  if (sodium_init() < 0) throw AuthError("libsodium cannot be initialised");
  const Key k = read_key_file(path_);
  store(k, false, 0);
  poll(0);  // records the file's signature; nothing changed
  reloads_.store(0);
}

KeyRing::KeyRing(const Key& key, int64_t grace_us) : grace_us_(grace_us) {
  if (sodium_init() < 0) throw AuthError("libsodium cannot be initialised");
  store(key, false, 0);
}

void KeyRing::store_slot(Slot* slot, const Key& key, bool valid) noexcept {
  slot->id.store(key.id, std::memory_order_relaxed);
  slot->valid.store(valid, std::memory_order_relaxed);
  for (size_t w = 0; w < slot->words.size(); ++w) {
    uint64_t v = 0;
    std::memcpy(&v, key.bytes.data() + 8 * w, 8);
    slot->words[w].store(v, std::memory_order_relaxed);
  }
}

void KeyRing::load_slot(const Slot& slot, Key* key, bool* valid) noexcept {
  key->id = slot.id.load(std::memory_order_relaxed);
  *valid = slot.valid.load(std::memory_order_relaxed);
  for (size_t w = 0; w < slot.words.size(); ++w) {
    const uint64_t v = slot.words[w].load(std::memory_order_relaxed);
    std::memcpy(key->bytes.data() + 8 * w, &v, 8);
  }
}

// Seqlock writer: odd while writing. Called with writer_ held (or from a constructor).
void KeyRing::store(const Key& current, bool keep_previous, int64_t now_monotonic_us) {
  Key old;
  bool old_valid = false;
  load_slot(current_, &old, &old_valid);
  const uint32_t s = seq_.load(std::memory_order_relaxed);
  seq_.store(s + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  if (keep_previous && old_valid && old.id != current.id) {
    store_slot(&previous_, old, true);
    previous_until_us_ = now_monotonic_us + grace_us_;
  } else {
    store_slot(&previous_, Key{}, false);
  }
  store_slot(&current_, current, true);
  seq_.store(s + 2, std::memory_order_release);
}

void KeyRing::rotate(const Key& key, int64_t now_monotonic_us) {
  std::lock_guard<std::mutex> lock(writer_);
  store(key, true, now_monotonic_us);
  reloads_.fetch_add(1, std::memory_order_relaxed);
}

bool KeyRing::poll(int64_t now_monotonic_us) {
  std::lock_guard<std::mutex> lock(writer_);
  if (previous_.valid.load(std::memory_order_relaxed) && now_monotonic_us >= previous_until_us_) {
    Key cur;
    bool valid = false;
    load_slot(current_, &cur, &valid);
    store(cur, false, now_monotonic_us);  // the grace is over
  }
  if (path_.empty()) return false;
  struct stat st{};
  std::string signature;
  if (::stat(path_.c_str(), &st) == 0) {
    std::ostringstream os;
    os << st.st_ino << ':' << st.st_size << ':' << st.st_mtim.tv_sec << '.' << st.st_mtim.tv_nsec << ':' << st.st_mode;
    signature = os.str();
  } else {
    signature = "missing";
  }
  if (signature == file_signature_) return false;
  const bool first = file_signature_.empty();
  file_signature_ = signature;
  if (first) return false;
  try {
    const Key k = read_key_file(path_);
    Key cur;
    bool valid = false;
    load_slot(current_, &cur, &valid);
    if (k.id == cur.id && k.bytes == cur.bytes) return false;  // touched, same key
    store(k, true, now_monotonic_us);
    reloads_.fetch_add(1, std::memory_order_relaxed);
    last_error_.clear();
    return true;
  } catch (const AuthError& e) {
    // A half-made or badly protected file must not take the robot down: keep the old keys.
    reload_failures_.fetch_add(1, std::memory_order_relaxed);
    last_error_ = e.what();
    return false;
  }
}

uint32_t KeyRing::current_id() const noexcept { return current_.id.load(std::memory_order_relaxed); }

std::string KeyRing::last_error() const {
  std::lock_guard<std::mutex> lock(writer_);
  return last_error_;
}

void KeyRing::refresh(Snapshot* snap) const noexcept {
  const uint32_t s1 = seq_.load(std::memory_order_acquire);
  if (s1 == snap->version || (s1 & 1U) != 0) return;  // unchanged, or being written: keep the copy
  Snapshot next;
  bool cur_valid = false;
  load_slot(current_, &next.current, &cur_valid);
  load_slot(previous_, &next.previous, &next.have_previous);
  std::atomic_thread_fence(std::memory_order_acquire);
  if (seq_.load(std::memory_order_relaxed) != s1) return;  // torn: try again next message
  next.version = s1;
  *snap = next;
}

// ---- context ------------------------------------------------------------------------------

Context::Context(Policy policy, std::shared_ptr<KeyRing> keys, std::string sender)
    : policy_(std::move(policy)), keys_(std::move(keys)), sender_(std::move(sender)) {
  if (!valid_sender_id(sender_))
    throw AuthError("auth: sender id '" + sender_ + "' must be 1-15 characters of A-Z a-z 0-9 _ . - (" +
                    std::string(kSenderEnv) + ")");
  if (keys_ == nullptr) throw AuthError("auth: no key ring");
}

std::shared_ptr<Context> Context::from_env() {
  const char* text = std::getenv(kPolicyEnv);
  if (text == nullptr || text[0] == '\0') return nullptr;
  Policy p = Policy::parse(text);
  const char* sender_env = std::getenv(kSenderEnv);
  std::string sender = sender_env != nullptr && sender_env[0] != '\0'
                           ? std::string(sender_env)
                           : std::string(program_invocation_short_name).substr(0, kMaxSenderLength);
  auto keys = std::make_shared<KeyRing>(p.key_file, p.grace_us);
  return std::make_shared<Context>(std::move(p), std::move(keys), std::move(sender));
}

uint64_t Context::next_counter() noexcept {
  const auto now = static_cast<uint64_t>(std::max<int64_t>(0, wall_clock_us()));
  uint64_t prev = counter_.load(std::memory_order_relaxed);
  uint64_t next = 0;
  do {
    next = std::max(prev + 1, now);
  } while (!counter_.compare_exchange_weak(prev, next, std::memory_order_relaxed));
  return next;
}

// ---- signing and verification -------------------------------------------------------------

void compute_mac(const uint8_t key[kKeyBytes], const std::string& channel, const uint8_t* payload,
                 size_t payload_size, const uint8_t* trailer_head, uint8_t* mac) noexcept {
  crypto_generichash_state st;
  crypto_generichash_init(&st, key, kKeyBytes, kMacBytes);
  crypto_generichash_update(&st, reinterpret_cast<const unsigned char*>(kDomain), sizeof kDomain);
  // Lengths first: (channel, payload) pairs cannot be re-split into another valid pair.
  uint8_t len[8];
  put_u32(len, static_cast<uint32_t>(channel.size()));
  put_u32(len + 4, static_cast<uint32_t>(payload_size));
  crypto_generichash_update(&st, len, sizeof len);
  crypto_generichash_update(&st, reinterpret_cast<const unsigned char*>(channel.data()), channel.size());
  crypto_generichash_update(&st, payload, payload_size);
  crypto_generichash_update(&st, trailer_head, kTrailerSignedBytes);
  crypto_generichash_final(&st, mac, kMacBytes);
}

Signer::Signer(std::shared_ptr<Context> context, std::string channel)
    : context_(std::move(context)), channel_(std::move(channel)) {
  sender_ = pack_sender(context_->sender());
  keys_.version = 0;
  context_->keys().refresh(&keys_);
}

void Signer::set_sender(const std::string& sender) {
  if (!valid_sender_id(sender)) throw AuthError("auth: sender id '" + sender + "' is not valid");
  sender_ = pack_sender(sender);
}

void Signer::sign(uint8_t* buf, size_t payload_size) noexcept {
  context_->keys().refresh(&keys_);
  uint8_t* t = buf + payload_size;
  std::memcpy(t, kMagic, 4);
  put_u32(t + 4, keys_.current.id);
  std::memcpy(t + 8, sender_.data(), kSenderBytes);
  put_u64(t + 24, context_->next_counter());
  put_u64(t + 32, static_cast<uint64_t>(wall_clock_us()));
  compute_mac(keys_.current.bytes.data(), channel_, buf, payload_size, t, t + kTrailerSignedBytes);
  context_->stats().messages_signed.fetch_add(1, std::memory_order_relaxed);
}

Verifier::Verifier(std::shared_ptr<Context> context, const ChannelRule& rule)
    : context_(std::move(context)), channel_(rule.channel) {
  for (const auto& s : rule.senders) {
    if (s == "*") any_sender_ = true;
    else allowed_.push_back(pack_sender(s));
  }
  keys_.version = 0;
  context_->keys().refresh(&keys_);
}

Verdict Verifier::verify(const uint8_t* data, size_t size, size_t* payload_size) noexcept {
  return verify_at(data, size, wall_clock_us(), payload_size);
}

Verdict Verifier::verify_at(const uint8_t* data, size_t size, int64_t now_wall_us, size_t* payload_size) noexcept {
  Verdict v = Verdict::kOk;
  const uint8_t* t = size >= kTrailerBytes ? data + size - kTrailerBytes : nullptr;
  const size_t payload = size - kTrailerBytes;
  uint32_t key_id = 0;
  std::array<char, kSenderBytes> sender{};
  const uint8_t* key = nullptr;
  if (t == nullptr || std::memcmp(t, kMagic, 4) != 0) {
    v = Verdict::kUnsigned;
  } else {
    context_->keys().refresh(&keys_);
    key_id = get_u32(t + 4);
    if (key_id == keys_.current.id) key = keys_.current.bytes.data();
    else if (keys_.have_previous && key_id == keys_.previous.id) key = keys_.previous.bytes.data();
    if (key == nullptr) v = Verdict::kUnknownKey;
  }
  if (v == Verdict::kOk) {
    uint8_t mac[kMacBytes];
    compute_mac(key, channel_, data, payload, t, mac);
    if (sodium_memcmp(mac, t + kTrailerSignedBytes, kMacBytes) != 0) v = Verdict::kBadMac;
  }
  Seen* entry = nullptr;
  uint64_t counter = 0;
  if (v == Verdict::kOk) {
    const auto sent_us = static_cast<int64_t>(get_u64(t + 32));
    const int64_t skew = now_wall_us - sent_us;
    if (skew > context_->policy().window_us || skew < -context_->policy().window_us) v = Verdict::kStale;
  }
  if (v == Verdict::kOk) {
    std::memcpy(sender.data(), t + 8, kSenderBytes);
    sender[kSenderBytes - 1] = '\0';
    bool allowed = any_sender_;
    for (const auto& a : allowed_) allowed = allowed || a == sender;
    if (!allowed) v = Verdict::kSenderDenied;
  }
  if (v == Verdict::kOk) {
    counter = get_u64(t + 24);
    Seen* oldest = &seen_[0];
    for (auto& s : seen_) {
      if (s.used && s.sender == sender) {
        entry = &s;
        break;
      }
      if (!s.used || (oldest->used && s.last_heard < oldest->last_heard)) oldest = &s;
    }
    if (entry != nullptr && counter <= entry->counter) v = Verdict::kReplay;
    if (entry == nullptr) {
      entry = oldest;
      entry->used = true;
      entry->sender = sender;
    }
  }
  if (v == Verdict::kOk) {
    entry->counter = counter;
    entry->last_heard = ++heard_;
    *payload_size = payload;
  }
  context_->stats().count(v);
  return v;
}

}  // namespace gap::auth
