// gap::auth and its hook in the LCM layer: MAC trailer, replay protection (counter and time
// window), sender allow-lists, key files (permissions like ssh), rotation with a grace
// period, garbage trailers, the fail-safe ESTOP engage, AUTH_STATUS.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/auth_status_t.hpp>
#include <gap/estop_t.hpp>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>
#include <vector>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/config.hpp"
#include "gap/common/lcm_node.hpp"

namespace fs = std::filesystem;
using gap::auth::Verdict;

namespace {

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/gap-test-auth-XXXXXX";
    path = mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

gap::auth::Policy policy_for(const std::string& key_file = "/nonexistent") {
  return gap::auth::Policy::parse("key_file=" + key_file + ";channel.POLICY_ACTION=expert,infer");
}

std::shared_ptr<gap::auth::Context> context(const std::shared_ptr<gap::auth::KeyRing>& keys,
                                            const std::string& sender = "expert",
                                            gap::auth::Policy p = policy_for()) {
  return std::make_shared<gap::auth::Context>(std::move(p), keys, sender);
}

std::vector<uint8_t> encoded_chunk(int64_t seq) {
  gap::action_chunk_t c{};
  c.seq = seq;
  c.horizon = 2;
  c.dt = 0.1;
  c.source = "test";
  c.position.assign(2, std::vector<double>(3, 0.3));
  c.orientation.assign(2, std::vector<double>{1, 0, 0, 0});
  c.gripper.assign(2, 1.0);
  std::vector<uint8_t> b(static_cast<size_t>(c.getEncodedSize()) + gap::auth::kTrailerBytes);
  REQUIRE(c.encode(b.data(), 0, c.getEncodedSize()) == c.getEncodedSize());
  return b;
}

std::vector<uint8_t> signed_chunk(gap::auth::Signer& signer, int64_t seq) {
  auto b = encoded_chunk(seq);
  signer.sign(b.data(), b.size() - gap::auth::kTrailerBytes);
  return b;
}

Verdict verify(gap::auth::Verifier& v, const std::vector<uint8_t>& b, size_t* payload = nullptr) {
  size_t p = 0;
  const Verdict r = v.verify(b.data(), b.size(), &p);
  if (payload != nullptr) *payload = p;
  return r;
}

}  // namespace

TEST_CASE("a signed message verifies and its payload still decodes with the trailer behind it", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto ctx = context(keys);
  gap::auth::Signer signer(ctx, "POLICY_ACTION");
  gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));
  const auto b = signed_chunk(signer, 5);
  size_t payload = 0;
  CHECK(verify(verifier, b, &payload) == Verdict::kOk);
  CHECK(payload == b.size() - gap::auth::kTrailerBytes);
  // The generated decoder reads only what the type needs: the whole buffer decodes too (what
  // lcm-spy, lcm-logger replays and gap-train do with an authenticated message).
  gap::action_chunk_t d{};
  CHECK(d.decode(b.data(), 0, static_cast<int>(b.size())) == static_cast<int>(payload));
  CHECK(d.seq == 5);
  CHECK(ctx->stats().messages_signed.load() == 1);
  CHECK(ctx->stats().verdicts[0].load() == 1);
}

TEST_CASE("tampering with any byte of payload or trailer breaks the MAC", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto ctx = context(keys);
  gap::auth::Signer signer(ctx, "POLICY_ACTION");
  const auto good = signed_chunk(signer, 1);
  for (size_t i = 0; i < good.size(); ++i) {
    gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));  // fresh: no replay state
    auto b = good;
    b[i] ^= 0x01;
    INFO("byte " << i);
    const Verdict v = verify(verifier, b);
    // The magic bytes make it unsigned, the key id unknown; everything else a bad MAC.
    CHECK(v != Verdict::kOk);
  }
  // The channel name is part of the MAC: the same bytes on another protected channel fail.
  gap::auth::ChannelRule other{"ARM_COMMAND", {"*"}};
  gap::auth::Verifier on_other(ctx, other);
  CHECK(verify(on_other, good) == Verdict::kBadMac);
  // Another key: bad MAC (same id) or unknown key.
  auto other_keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto other_ctx = context(other_keys);
  gap::auth::Verifier wrong_key(other_ctx, *other_ctx->policy().find("POLICY_ACTION"));
  CHECK(verify(wrong_key, good) == Verdict::kBadMac);
}

TEST_CASE("garbage trailers and short or random messages are rejected without a crash", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(3));
  auto ctx = context(keys);
  gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));
  std::mt19937 rng(11);
  uint64_t ok = 0;
  for (int n = 0; n < 20000; ++n) {
    std::vector<uint8_t> b(rng() % 300);
    for (auto& x : b) x = static_cast<uint8_t>(rng());
    if (b.size() >= gap::auth::kTrailerBytes && n % 2 == 0) {
      // A plausible trailer: right magic and key id, random counter, time now, random MAC.
      uint8_t* t = b.data() + b.size() - gap::auth::kTrailerBytes;
      std::memcpy(t, gap::auth::kMagic, 4);
      const uint32_t id = 3;
      std::memcpy(t + 4, &id, 4);
      const int64_t now = gap::auth::wall_clock_us();
      std::memcpy(t + 32, &now, 8);
    }
    size_t p = 0;
    if (verifier.verify(b.data(), b.size(), &p) == Verdict::kOk) ++ok;
  }
  CHECK(ok == 0);
  CHECK(ctx->stats().verdicts[static_cast<size_t>(Verdict::kBadMac)].load() > 5000);
  std::vector<uint8_t> empty;
  size_t p = 0;
  CHECK(verifier.verify(empty.data(), 0, &p) == Verdict::kUnsigned);
}

TEST_CASE("replay protection: a repeated or older counter and a message outside the time window are rejected", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto ctx = context(keys);
  gap::auth::Signer signer(ctx, "POLICY_ACTION");
  gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));
  const auto first = signed_chunk(signer, 1);
  const auto second = signed_chunk(signer, 2);
  CHECK(verify(verifier, first) == Verdict::kOk);
  CHECK(verify(verifier, first) == Verdict::kReplay);   // the same bytes again
  CHECK(verify(verifier, second) == Verdict::kOk);
  CHECK(verify(verifier, first) == Verdict::kReplay);   // an older one
  // A receiver that restarted (no counters) still refuses what is older than the window.
  gap::auth::Verifier restarted(ctx, *ctx->policy().find("POLICY_ACTION"));
  const auto third = signed_chunk(signer, 3);
  size_t p = 0;
  const int64_t window = ctx->policy().window_us;
  CHECK(restarted.verify_at(third.data(), third.size(), gap::auth::wall_clock_us() + window + 1000000, &p) ==
        Verdict::kStale);
  CHECK(restarted.verify_at(third.data(), third.size(), gap::auth::wall_clock_us() - window - 1000000, &p) ==
        Verdict::kStale);
  CHECK(restarted.verify_at(third.data(), third.size(), gap::auth::wall_clock_us(), &p) == Verdict::kOk);
  // Counters are per sender: another sender's lower counter is fine.
  auto ctx2 = context(keys, "infer");
  gap::auth::Signer other(ctx2, "POLICY_ACTION");
  CHECK(verify(verifier, signed_chunk(other, 1)) == Verdict::kOk);
  // A restarted sender starts above where it stopped: its counter follows the wall clock.
  auto ctx3 = context(keys, "expert");
  gap::auth::Signer restarted_sender(ctx3, "POLICY_ACTION");
  CHECK(verify(verifier, signed_chunk(restarted_sender, 4)) == Verdict::kOk);
}

TEST_CASE("a keyed sender that the policy does not allow on a channel is rejected", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto ctx = context(keys);
  gap::auth::Signer signer(ctx, "POLICY_ACTION");
  signer.set_sender("teleop");
  gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));
  CHECK(verify(verifier, signed_chunk(signer, 1)) == Verdict::kSenderDenied);
  signer.set_sender("infer");
  CHECK(verify(verifier, signed_chunk(signer, 2)) == Verdict::kOk);
  CHECK_THROWS_AS(signer.set_sender("a name that is far too long"), gap::auth::AuthError);
  CHECK_THROWS_AS(signer.set_sender("bad/name"), gap::auth::AuthError);
}

TEST_CASE("the policy: required channels are always protected and errors name the item", "[auth]") {
  const auto p = gap::auth::Policy::parse("key_file=/k;window_ms=500;channel.ARM_COMMAND=servo;channel.ARM_STATE=sim");
  for (const char* c : {"ESTOP", "ARM_COMMAND", "POLICY_ACTION", "SIM_CONTROL", "ARM_STATE"}) {
    INFO(c);
    CHECK(p.find(c) != nullptr);
  }
  CHECK(p.find("ARM_COMMAND")->senders == std::vector<std::string>{"servo"});
  CHECK(p.find("ESTOP")->senders == std::vector<std::string>{"*"});
  CHECK(p.find("SERVO_STATUS") == nullptr);
  CHECK(p.window_us == 500000);
  const auto round = gap::auth::Policy::parse(p.to_string());
  CHECK(round.to_string() == p.to_string());
  auto error_of = [](const std::string& text) {
    try {
      gap::auth::Policy::parse(text);
    } catch (const gap::auth::AuthError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(error_of("window_ms=5"), Catch::Contains("key_file is required"));
  CHECK_THAT(error_of("key_file=relative.key"), Catch::Contains("absolute"));
  CHECK_THAT(error_of("key_file=/k;colour=red"), Catch::Contains("unknown key 'colour'"));
  CHECK_THAT(error_of("key_file=/k;window_ms=-3"), Catch::Contains("window_ms"));
  CHECK_THAT(error_of("key_file=/k;channel.ESTOP=bad name"), Catch::Contains("sender 'bad name'"));
  CHECK_THAT(error_of("key_file=/k;channel.ESTOP="), Catch::Contains("names no sender"));
  CHECK_THAT(error_of("key_file=/k;channel.ESTOP=*;channel.ESTOP=*"), Catch::Contains("twice"));
}

TEST_CASE("key files: written 0600 and refused when group- or world-accessible or malformed", "[auth]") {
  TempDir dir;
  const std::string f = dir.file("robot.key");
  const auto k = gap::auth::generate_key(7);
  gap::auth::write_key_file(f, k);
  struct stat st{};
  REQUIRE(::stat(f.c_str(), &st) == 0);
  CHECK((st.st_mode & 0777) == 0600);
  const auto back = gap::auth::read_key_file(f);
  CHECK(back.id == 7);
  CHECK(back.bytes == k.bytes);
  for (mode_t mode : {0640, 0604, 0660, 0644, 0601, 0610}) {
    INFO("mode " << std::oct << mode);
    REQUIRE(::chmod(f.c_str(), mode) == 0);
    CHECK_THROWS_WITH(gap::auth::read_key_file(f), Catch::Contains("group or others") && Catch::Contains("chmod 600"));
  }
  REQUIRE(::chmod(f.c_str(), 0400) == 0);
  CHECK_NOTHROW(gap::auth::read_key_file(f));
  CHECK_THROWS_WITH(gap::auth::read_key_file(dir.file("missing.key")), Catch::Contains("gap-keygen"));
  CHECK_THROWS_WITH(gap::auth::read_key_file(dir.path.string()), Catch::Contains("not a regular file"));
  auto write_raw = [&](const std::string& name, const std::string& text) {
    const std::string p = dir.file(name);
    std::ofstream(p) << text;
    ::chmod(p.c_str(), 0600);
    return p;
  };
  CHECK_THROWS_WITH(gap::auth::read_key_file(write_raw("a", "id 1\n")), Catch::Contains("needs an 'id' and a 'key'"));
  CHECK_THROWS_WITH(gap::auth::read_key_file(write_raw("b", "id 1\nkey abc\n")), Catch::Contains("hexadecimal"));
  CHECK_THROWS_WITH(gap::auth::read_key_file(write_raw("c", "id -1\nkey " + std::string(64, 'a') + "\n")),
                    Catch::Contains("id must be"));
  CHECK_THROWS_WITH(gap::auth::read_key_file(write_raw("d", "secret 1\n")), Catch::Contains("unknown entry"));
  CHECK_NOTHROW(gap::auth::read_key_file(write_raw("e", "# c\n\nid 9\nkey " + std::string(64, 'f') + "\n")));
}

TEST_CASE("rotation: a changed key file is taken, the previous key is accepted for the grace period only", "[auth]") {
  TempDir dir;
  const std::string f = dir.file("robot.key");
  gap::auth::write_key_file(f, gap::auth::generate_key(1));
  const int64_t grace_us = 5000000;
  auto keys = std::make_shared<gap::auth::KeyRing>(f, grace_us);
  auto ctx = context(keys);
  gap::auth::Signer old_signer(ctx, "POLICY_ACTION");
  gap::auth::Verifier verifier(ctx, *ctx->policy().find("POLICY_ACTION"));
  const auto before = signed_chunk(old_signer, 1);  // signed with key 1, in flight over the rotation
  CHECK(keys->poll(1000) == false);                 // nothing changed
  // A refused file (world-readable) keeps the old key and counts the failure.
  {
    const std::string bad = dir.file("bad.key");
    gap::auth::write_key_file(bad, gap::auth::generate_key(2));
    ::chmod(bad.c_str(), 0644);
    fs::rename(bad, f);
  }
  CHECK(keys->poll(2000) == false);
  CHECK(keys->reload_failures() == 1);
  CHECK_THAT(keys->last_error(), Catch::Contains("group or others"));
  CHECK(keys->current_id() == 1);
  // gap-keygen --rotate: id 2, written 0600.
  gap::auth::write_key_file(f, gap::auth::generate_key(2));
  const int64_t t_rotate = 3000;
  CHECK(keys->poll(t_rotate) == true);
  CHECK(keys->current_id() == 2);
  CHECK(keys->reloads() == 1);
  gap::auth::Signer new_signer(ctx, "POLICY_ACTION");  // the same context: signs with key 2 now
  CHECK(verify(verifier, before) == Verdict::kOk);   // previous key, within the grace
  const auto after = signed_chunk(new_signer, 2);
  CHECK(verify(verifier, after) == Verdict::kOk);
  const auto late_old = signed_chunk(old_signer, 3);  // old_signer refreshed too: key 2
  CHECK(verify(verifier, late_old) == Verdict::kOk);
  CHECK(keys->poll(t_rotate + grace_us - 1) == false);
  gap::auth::Verifier verifier2(ctx, *ctx->policy().find("POLICY_ACTION"));
  CHECK(verify(verifier2, before) == Verdict::kOk);  // still in grace
  CHECK(keys->poll(t_rotate + grace_us) == false);   // grace over: key 1 dropped
  gap::auth::Verifier verifier3(ctx, *ctx->policy().find("POLICY_ACTION"));
  CHECK(verify(verifier3, before) == Verdict::kUnknownKey);
  CHECK(verify(verifier3, after) == Verdict::kOk);
}

TEST_CASE("over memq: protected channels are signed and verified and rejections are counted per subscription", "[auth]") {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  auto policy = policy_for();
  policy.status_us = 0;
  auto ctx = context(keys, "expert", policy);
  gap::LcmNode node("memq://", ctx);
  gap::Publisher<gap::action_chunk_t> pub(node, gap::channels::kPolicyAction);
  gap::Publisher<gap::estop_t> estop_pub(node, gap::channels::kEstop);
  gap::Publisher<gap::auth_status_t> unprotected(node, gap::channels::kAuthStatus);
  CHECK(pub.signs());
  CHECK_FALSE(unprotected.signs());
  gap::QueuedSubscription<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 100);
  gap::QueuedSubscription<gap::estop_t> estops(node, gap::channels::kEstop, 100);
  std::vector<std::vector<uint8_t>> raw;
  struct Tap {
    std::vector<std::vector<uint8_t>>* out;
    void on(const lcm::ReceiveBuffer* rb, const std::string&) {
      const auto* d = static_cast<const uint8_t*>(rb->data);
      out->emplace_back(d, d + rb->data_size);
    }
  } tap{&raw};
  node.lcm().subscribe(gap::channels::kPolicyAction, &Tap::on, &tap);

  gap::action_chunk_t c{};
  c.horizon = 0;
  c.source = "t";
  pub.publish(&c);
  node.handle_pending();
  REQUIRE(chunks.size() == 1);
  REQUIRE(raw.size() == 1);
  // An attacker: the same message unsigned, and the signed one replayed.
  const auto unsigned_bytes = std::vector<uint8_t>(raw[0].begin(), raw[0].end() - gap::auth::kTrailerBytes);
  node.lcm().publish(gap::channels::kPolicyAction, unsigned_bytes.data(), static_cast<unsigned>(unsigned_bytes.size()));
  node.lcm().publish(gap::channels::kPolicyAction, raw[0].data(), static_cast<unsigned>(raw[0].size()));
  node.handle_pending();
  CHECK(chunks.size() == 1);
  CHECK(chunks.counters().auth_rejected == 2);
  CHECK(chunks.counters().decode_failures == 0);

  // ESTOP: engage from anyone, release only signed.
  const uint64_t rejected_before = ctx->stats().rejected();
  gap::estop_t e{};
  e.source = "panel";
  e.reason = "test";
  e.engage = true;
  std::vector<uint8_t> b(static_cast<size_t>(e.getEncodedSize()));
  e.encode(b.data(), 0, static_cast<int>(b.size()));
  node.lcm().publish(gap::channels::kEstop, b.data(), static_cast<unsigned>(b.size()));
  e.engage = false;
  b.assign(static_cast<size_t>(e.getEncodedSize()), 0);
  e.encode(b.data(), 0, static_cast<int>(b.size()));
  node.lcm().publish(gap::channels::kEstop, b.data(), static_cast<unsigned>(b.size()));
  node.handle_pending();
  REQUIRE(estops.size() == 1);
  CHECK(estops.front().engage);
  estops.pop();
  CHECK(estops.counters().auth_rejected == 1);
  estop_pub.publish(&e);  // a keyed release
  node.handle_pending();
  REQUIRE(estops.size() == 1);
  CHECK_FALSE(estops.front().engage);
  CHECK(ctx->stats().fail_safe_accepted.load() == 1);
  // The engage went through: a fail-safe acceptance, not a rejection; the unsigned release is one.
  CHECK(ctx->stats().rejected() - rejected_before == 1);
}

TEST_CASE("AUTH_STATUS carries the process's counts and a rotation is taken without a restart", "[auth]") {
  TempDir dir;
  const std::string f = dir.file("robot.key");
  gap::auth::write_key_file(f, gap::auth::generate_key(1));
  auto policy = gap::auth::Policy::parse("key_file=" + f + ";reload_ms=20;status_ms=50;grace_ms=60000");
  auto ctx = std::make_shared<gap::auth::Context>(policy, std::make_shared<gap::auth::KeyRing>(f, policy.grace_us),
                                                  "servo");
  gap::LcmNode node("memq://", ctx);
  gap::QueuedSubscription<gap::auth_status_t> status(node, gap::channels::kAuthStatus, 1000);
  gap::QueuedSubscription<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 100);
  gap::Publisher<gap::action_chunk_t> pub(node, gap::channels::kPolicyAction);
  const std::vector<uint8_t> junk(100, 0x5a);
  node.lcm().publish(gap::channels::kPolicyAction, junk.data(), static_cast<unsigned>(junk.size()));
  gap::action_chunk_t c{};
  c.source = "t";
  pub.publish(&c);
  gap::auth::write_key_file(f, gap::auth::generate_key(2));  // rotate while running
  gap::auth_status_t last{};
  bool seen = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (std::chrono::steady_clock::now() < deadline) {
    node.handle_for(50);
    while (!status.empty()) {
      last = status.front();
      status.pop();
      seen = true;
    }
    if (seen && last.key_id == 2 && last.rejected_unsigned >= 1 && last.messages_verified >= 1) break;
  }
  REQUIRE(seen);
  CHECK(last.sender == "servo");
  CHECK(last.key_id == 2);
  CHECK(last.key_reloads == 1);
  CHECK(last.rejected_unsigned == 1);
  CHECK(last.rejected == 1);
  CHECK(last.messages_verified == 1);
  CHECK(last.messages_signed == 1);
  CHECK(chunks.counters().auth_rejected == 1);
  // After the rotation the same publisher signs with key 2 and is still accepted.
  pub.publish(&c);
  node.handle_pending();
  CHECK(chunks.counters().decoded == 2);
}

TEST_CASE("GAP_AUTH unset is off and a malformed one or a refused key file is a ConfigError", "[auth]") {
  TempDir dir;
  ::unsetenv("GAP_AUTH");
  {
    gap::LcmNode node("memq://");
    CHECK(node.auth() == nullptr);
  }
  ::setenv("GAP_AUTH", "key_file=/nonexistent/robot.key", 1);
  CHECK_THROWS_AS(gap::LcmNode("memq://"), gap::ConfigError);
  const std::string f = dir.file("robot.key");
  gap::auth::write_key_file(f, gap::auth::generate_key(4));
  ::chmod(f.c_str(), 0644);
  ::setenv("GAP_AUTH", ("key_file=" + f).c_str(), 1);
  CHECK_THROWS_WITH(gap::LcmNode("memq://"), Catch::Contains("group or others"));
  ::chmod(f.c_str(), 0600);
  ::setenv("GAP_AUTH_SENDER", "sim", 1);
  {
    gap::LcmNode node("memq://");
    REQUIRE(node.auth() != nullptr);
    CHECK(node.auth()->sender() == "sim");
    CHECK(node.auth()->keys().current_id() == 4);
  }
  ::setenv("GAP_AUTH_SENDER", "not a valid id", 1);
  CHECK_THROWS_AS(gap::LcmNode("memq://"), gap::ConfigError);
  ::unsetenv("GAP_AUTH");
  ::unsetenv("GAP_AUTH_SENDER");
}
