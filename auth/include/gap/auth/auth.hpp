#pragma once
/// @file auth.hpp
/// Authenticated LCM channels (docs/auth.md): a per-robot key file, the policy (which
/// channels require a MAC, which senders may send them), signing and allocation-free
/// verification with replay protection, and key rotation without a restart.
///
/// This header does not include libsodium; gap::common's LcmNode / Publisher /
/// subscriptions use it, so a node gets authentication without code of its own.
#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "gap/auth/wire.hpp"

namespace gap::auth {

/// A key file, policy or sender id problem; the message names the file or the key.
class AuthError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Environment variables through which gap-launch hands the policy and each child's sender
/// id to its processes (any process started by hand may set them too).
inline constexpr const char* kPolicyEnv = "GAP_AUTH";
inline constexpr const char* kSenderEnv = "GAP_AUTH_SENDER";

/// True for 1..15 characters of [A-Za-z0-9_.-].
bool valid_sender_id(const std::string& id) noexcept;

/// One protected channel: the senders that may publish it ("*": any holder of the key).
struct ChannelRule {
  std::string channel;
  std::vector<std::string> senders;
};

/// Which channels require a MAC. ESTOP, ARM_COMMAND, POLICY_ACTION and SIM_CONTROL always
/// do when authentication is on (an ESTOP *engage* is accepted without one: fail-safe).
struct Policy {
  std::string key_file;         ///< absolute path of the robot's key file
  int64_t window_us = 2000000;  ///< accepted |receiver wall clock - sender wall clock|
  int64_t grace_us = 30000000;  ///< the previous key stays valid this long after a rotation
  int64_t reload_us = 500000;   ///< how often the key file is checked for a change
  int64_t status_us = 1000000;  ///< AUTH_STATUS period; 0: none
  std::vector<ChannelRule> channels;

  /// The rule of `channel`, or nullptr if it is not protected.
  const ChannelRule* find(const std::string& channel) const noexcept;
  /// The one-line form handed to children in $GAP_AUTH:
  /// `key_file=/k;window_ms=2000;grace_ms=30000;reload_ms=500;status_ms=1000;channel.ESTOP=*;...`
  std::string to_string() const;
  /// Parses to_string()'s form; adds the always-protected channels missing from it (any
  /// sender). @throws AuthError naming the item.
  static Policy parse(const std::string& text);
  /// ESTOP, ARM_COMMAND, POLICY_ACTION, SIM_CONTROL.
  static const std::vector<std::string>& required_channels();
};

struct Key {
  uint32_t id = 0;
  std::array<uint8_t, kKeyBytes> bytes{};
};

/// A fresh random key.
Key generate_key(uint32_t id);
/// Reads a key file made by gap-keygen. Refuses (like ssh) one that is not a regular file,
/// is readable or writable by group or others, or is owned by another user.
/// @throws AuthError naming the file and what to do.
Key read_key_file(const std::string& path);
/// Writes a key file with mode 0600 through a temporary file and rename (a reader never
/// sees half a key). @throws AuthError
void write_key_file(const std::string& path, const Key& key);

/// The current key and, for `grace_us` after a rotation, the previous one. Readers (signers,
/// verifiers, on real-time threads) never block and never allocate: they copy the keys under
/// a sequence counter and keep their last good copy if a reload is in progress.
class KeyRing {
 public:
  /// Loads `path`. @throws AuthError
  KeyRing(std::string path, int64_t grace_us);
  /// A ring holding `key`, with no file (tests, benchmarks).
  explicit KeyRing(const Key& key, int64_t grace_us = 30000000);
  KeyRing(const KeyRing&) = delete;
  KeyRing& operator=(const KeyRing&) = delete;

  /// Checks the file; takes a changed one (the old key becomes the previous key until
  /// now + grace), keeps the old keys if the new file is refused, drops the previous key once
  /// its grace is over. Call from one non-real-time thread. @return true if a key was taken.
  bool poll(int64_t now_monotonic_us);
  /// Installs `key` as current, as a file change would (tests, benchmarks).
  void rotate(const Key& key, int64_t now_monotonic_us);

  uint32_t current_id() const noexcept;
  uint64_t reloads() const noexcept { return reloads_.load(std::memory_order_relaxed); }
  uint64_t reload_failures() const noexcept { return reload_failures_.load(std::memory_order_relaxed); }
  /// The last refusal's reason (empty if none); not for real-time threads.
  std::string last_error() const;
  const std::string& path() const noexcept { return path_; }

  /// A reader's copy of the ring (what signing and verification use).
  struct Snapshot {
    uint32_t version = 0;  ///< the sequence number it was copied at (even)
    bool have_previous = false;
    Key current;
    Key previous;
  };
  /// Refreshes `*snap` if the ring changed since it was copied; keeps it as is while a write
  /// is in progress. Lock-free, allocation-free.
  void refresh(Snapshot* snap) const noexcept;

 private:
  struct Slot {
    std::atomic<uint32_t> id{0};
    std::atomic<bool> valid{false};
    std::array<std::atomic<uint64_t>, kKeyBytes / 8> words{};
  };
  void store(const Key& current, bool keep_previous, int64_t now_monotonic_us);
  void store_slot(Slot* slot, const Key& key, bool valid) noexcept;
  static void load_slot(const Slot& slot, Key* key, bool* valid) noexcept;

  std::string path_;
  int64_t grace_us_;
  std::atomic<uint32_t> seq_{2};
  Slot current_;
  Slot previous_;
  mutable std::mutex writer_;  // poll() / rotate() only; readers never take it
  int64_t previous_until_us_ = 0;
  std::string file_signature_;
  std::string last_error_;
  std::atomic<uint64_t> reloads_{0};
  std::atomic<uint64_t> reload_failures_{0};
};

/// What verification decided.
enum class Verdict : uint8_t {
  kOk = 0,
  kUnsigned,      ///< no trailer
  kBadMac,        ///< forged, corrupted or signed with another key
  kUnknownKey,    ///< key id neither current nor previous-in-grace
  kReplay,        ///< counter not above the last one accepted from that sender
  kStale,         ///< sender's time outside the window
  kSenderDenied,  ///< authentic, but that sender may not publish this channel
};
inline constexpr int kVerdictCount = 7;
const char* to_string(Verdict v) noexcept;

/// A process's totals (relaxed atomics: counted from any thread, read by the status thread).
struct Stats {
  std::atomic<uint64_t> messages_signed{0};
  std::atomic<uint64_t> fail_safe_accepted{0};
  std::array<std::atomic<uint64_t>, kVerdictCount> verdicts{};
  void count(Verdict v) noexcept { verdicts[static_cast<size_t>(v)].fetch_add(1, std::memory_order_relaxed); }
  uint64_t rejected() const noexcept;
};

/// One process's authentication: its policy, the robot's keys, its sender id, its counter.
class Context {
 public:
  /// @throws AuthError if the sender id is not valid_sender_id().
  Context(Policy policy, std::shared_ptr<KeyRing> keys, std::string sender);
  /// From $GAP_AUTH (the policy; loads its key file) and $GAP_AUTH_SENDER (default: the
  /// program's name); nullptr when GAP_AUTH is unset or empty. @throws AuthError
  static std::shared_ptr<Context> from_env();

  const Policy& policy() const noexcept { return policy_; }
  KeyRing& keys() const noexcept { return *keys_; }
  const std::shared_ptr<KeyRing>& key_ring() const noexcept { return keys_; }
  const std::string& sender() const noexcept { return sender_; }
  /// Strictly increasing, and at least the wall clock in us: a restarted sender starts above
  /// where it stopped (as long as it sent fewer than one message per us).
  uint64_t next_counter() noexcept;
  Stats& stats() noexcept { return stats_; }
  const Stats& stats() const noexcept { return stats_; }

 private:
  Policy policy_;
  std::shared_ptr<KeyRing> keys_;
  std::string sender_;
  std::atomic<uint64_t> counter_{0};
  Stats stats_;
};

/// Signs one channel's messages. sign() is allocation-free and never throws.
class Signer {
 public:
  Signer(std::shared_ptr<Context> context, std::string channel);
  /// Signs as another sender id (tests: a keyed process that is not allowed on a channel).
  /// @throws AuthError if not valid_sender_id().
  void set_sender(const std::string& sender);
  /// Writes the trailer at buf + payload_size; buf must hold payload_size + kTrailerBytes.
  void sign(uint8_t* buf, size_t payload_size) noexcept;

 private:
  std::shared_ptr<Context> context_;
  std::string channel_;
  std::array<char, kSenderBytes> sender_{};
  KeyRing::Snapshot keys_;
};

/// Verifies one channel's messages for one receiver: MAC, key id, time window, sender
/// allowed, counter above the sender's last (a fixed table of kMaxSenders senders; when it is
/// full the sender heard least recently is forgotten, which the time window still covers).
class Verifier {
 public:
  static constexpr size_t kMaxSenders = 32;
  Verifier(std::shared_ptr<Context> context, const ChannelRule& rule);
  /// On kOk, *payload_size is the size without the trailer. Allocation-free, never throws.
  Verdict verify(const uint8_t* data, size_t size, size_t* payload_size) noexcept;
  /// verify() at a given wall-clock time [us] (tests).
  Verdict verify_at(const uint8_t* data, size_t size, int64_t now_wall_us, size_t* payload_size) noexcept;
  Context& context() const noexcept { return *context_; }

 private:
  struct Seen {
    std::array<char, kSenderBytes> sender{};
    uint64_t counter = 0;
    uint64_t last_heard = 0;  // verification number, for the least-recently-heard eviction
    bool used = false;
  };
  std::shared_ptr<Context> context_;
  std::string channel_;
  bool any_sender_ = false;
  std::vector<std::array<char, kSenderBytes>> allowed_;
  std::array<Seen, kMaxSenders> seen_{};
  uint64_t heard_ = 0;
  KeyRing::Snapshot keys_;
};

/// Low level, for tests and benchmarks: the MAC of a payload with its trailer's first
/// kTrailerSignedBytes, into mac[kMacBytes].
void compute_mac(const uint8_t key[kKeyBytes], const std::string& channel, const uint8_t* payload,
                 size_t payload_size, const uint8_t* trailer_head, uint8_t* mac) noexcept;

/// Wall clock [us] (CLOCK_REALTIME).
int64_t wall_clock_us() noexcept;

}  // namespace gap::auth
