// The 10 Hz path allocates nothing after start-up: device poll, tick, chunk publication.
// Over memq:// LCM's provider mallocs a copy of every published message, so (as in
// test_servo_alloc) operator new is what is counted here; udpm publishes without that copy.
#include <catch2/catch.hpp>

#include "alloc_counter.hpp"
#include "gap/teleop/teleop_node.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop;
using namespace gap::teleop::testing;

TEST_CASE("TeleopNode::step allocates nothing while driving, releasing and re-engaging") {
  Script s;
  s.key(0.1, BTN_TL, 1).abs(0.2, ABS_Y, -32767).abs(0.3, ABS_RX, 20000).tap(0.5, BTN_SOUTH);
  s.key(1.5, BTN_TL, 0).key(2.0, BTN_TL, 1).abs(2.1, ABS_Y, 32767).key(3.0, BTN_TL, 0);
  EvdevConfig ec;
  ec.device = s.write("alloc");
  TeleopConfig config;
  config.input = "evdev";
  gap::LcmNode node("memq://");
  gap::ManualClock clock(1'000'000);
  FakeArm arm(node);
  EvdevDevice device(ec);
  TeleopNode teleop(node, config, device, &clock);
  // Warm-up: the first messages size LCM's and the subscriptions' buffers.
  for (int i = 0; i < 300; ++i) {
    arm.publish(clock.now_us());
    node.handle_pending();
    teleop.step();
    node.handle_pending();
    clock.advance_us(1000);
  }
  const uint64_t chunks_before = teleop.counters().chunks;
  uint64_t news = 0;
  for (int i = 0; i < 3200; ++i) {
    arm.publish(clock.now_us());
    node.handle_pending();
    gap::testing::AllocationCounter count;
    teleop.step();
    news += count.news();
    node.handle_pending();
    clock.advance_us(1000);
  }
  CHECK(teleop.counters().chunks - chunks_before >= 20);
  CHECK(teleop.counters().engagements == 2);
  CHECK(teleop.counters().stop_chunks == 2);
  CHECK(news == 0);
}
