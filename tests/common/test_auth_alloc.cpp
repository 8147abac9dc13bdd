// Verification and signing allocate nothing: the servo's tick over memq with authentication
// on (ARM_STATE and POLICY_ACTION verified, ARM_COMMAND signed) and an attacker's garbage
// arriving between ticks, in the style of test_servo_alloc. This binary links
// gap_alloc_counter (replaced operator new/delete, interposed malloc); LCM's memq provider
// itself mallocs a copy of every published message, so the node is checked for operator new
// and the bare Signer / Verifier for both.
#include <catch2/catch.hpp>

#include <random>

#include "../controller/servo_test_util.hpp"
#include "alloc_counter.hpp"
#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/controller/servo_node.hpp"

using Counting = gap::testing::AllocationCounter;

namespace {
std::shared_ptr<gap::auth::Context> context() {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  return std::make_shared<gap::auth::Context>(
      gap::auth::Policy::parse("key_file=/unused;status_ms=0;channel.ARM_STATE=*"), keys, "servo");
}
}  // namespace

TEST_CASE("Signer and Verifier: zero allocations over 20000 messages good and bad", "[alloc][auth]") {
  auto ctx = context();
  gap::auth::Signer signer(ctx, gap::channels::kArmState);
  gap::auth::Verifier verifier(ctx, *ctx->policy().find(gap::channels::kArmState));
  std::vector<uint8_t> buf(400 + gap::auth::kTrailerBytes, 0x11), bad = buf;
  std::mt19937 rng(1);
  uint64_t ok = 0, news = 0, mallocs = 0;
  {
    Counting count;
    for (int k = 0; k < 20000; ++k) {
      signer.sign(buf.data(), 400);
      size_t payload = 0;
      if (verifier.verify(buf.data(), buf.size(), &payload) == gap::auth::Verdict::kOk) ++ok;
      verifier.verify(buf.data(), buf.size(), &payload);  // replayed
      bad = buf;
      bad[rng() % bad.size()] ^= 0x40;
      verifier.verify(bad.data(), bad.size(), &payload);  // corrupted
      if (k == 10000) ctx->keys().rotate(gap::auth::generate_key(2), 0);  // (the rotation itself may allocate)
      if (k == 10000) count.reset();
    }
    news = count.news();
    mallocs = count.mallocs();
  }
  CHECK(ok == 20000);
  CHECK(news == 0);
  CHECK(mallocs == 0);
}

TEST_CASE("ServoNode over memq with auth on: no operator new per tick with an attacker on the bus", "[alloc][auth]") {
  gap::rt_log_start();
  const auto& model = gap::controller::testing::gap6();
  gap::LcmNode node("memq://", context());
  gap::controller::ServoNode servo(node, model, gap::controller::testing::default_config());
  gap::Publisher<gap::arm_state_t> state_pub(node, gap::channels::kArmState);
  gap::Publisher<gap::action_chunk_t> chunk_pub(node, gap::channels::kPolicyAction, 16384);
  gap::LatestSubscription<gap::arm_command_t> cmd_sub(node, gap::channels::kArmCommand);
  REQUIRE(state_pub.signs());
  REQUIRE(chunk_pub.signs());
  const Eigen::Quaterniond down(gap::controller::testing::fk(model, {0, 0, 0, 0, 0, 0}).linear());
  gap::controller::testing::FakeArm arm(model);
  arm.state.utime = 1000000;
  auto chunk = gap::controller::testing::ee_chunk(0, 0, Eigen::Vector3d(0.35, 0.05, 0.3), down);
  std::vector<uint8_t> garbage(700, 0x5a);
  auto tick = [&](int k) {
    if (k % 100 == 0) {
      chunk.obs_utime = arm.state.utime;
      chunk.utime = arm.state.utime;
      chunk.position[0][0] = 0.35 + 0.0001 * (k % 1000);
      chunk_pub.publish(&chunk);
    }
    if (k % 50 == 25) {  // unsigned junk on every protected channel the servo hears
      for (const char* ch : {gap::channels::kArmState, gap::channels::kPolicyAction, gap::channels::kEstop})
        node.lcm().publish(ch, garbage.data(), static_cast<unsigned>(garbage.size()));
    }
    state_pub.publish(&arm.state);
    node.handle_pending();  // servo verifies, answers, signs
    node.handle_pending();  // command arrives (verified)
    const gap::arm_command_t* c = cmd_sub.take();
    if (c != nullptr) arm.next(*c);
    else arm.state.utime += 1000;
    servo.poll(gap::monotonic_us());
  };
  for (int k = 0; k < 2000; ++k) tick(k);  // warm-up: LCM decode buffers reach their size
  uint64_t news = 0;
  {
    Counting count;
    for (int k = 2000; k < 12000; ++k) tick(k);
    news = count.news();
  }
  CHECK(servo.core().counters().ticks == 12000);
  CHECK(servo.core().state() == gap::servo_status_t::STATE_TRACKING + 0);
  CHECK(node.auth()->stats().verdicts[static_cast<size_t>(gap::auth::Verdict::kUnsigned)].load() >= 3 * 200);
  CHECK(node.auth()->stats().messages_signed.load() > 2 * 12000);
  CHECK(news == 0);
}
