// Zero heap allocations per tick: this binary links gap_alloc_counter (replaced global
// operator new/delete, interposed malloc/calloc/realloc), counting calls made by the test
// thread while counting is on. The core is checked for both; the LCM node over memq:// for
// operator new (LCM's memq provider itself mallocs a copy of every published message,
// outside our code).
#include <catch2/catch.hpp>

#include <cstdlib>
#include <new>
#include <random>

#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/controller/servo_core.hpp"
#include "gap/controller/servo_node.hpp"
#include "alloc_counter.hpp"
#include "servo_test_util.hpp"

using Counting = gap::testing::AllocationCounter;

namespace {
const Eigen::Quaterniond kDown =
    Eigen::Quaterniond(gap::controller::testing::fk(gap::controller::testing::gap6(), {0, 0, 0, 0, 0, 0}).linear());
}

TEST_CASE("the counting hooks see allocations", "[alloc]") {
  Counting c;
  std::vector<int>* v = new std::vector<int>(100);
  void* volatile m = std::malloc(10);  // volatile: GCC may elide an unused malloc/free pair
  const uint64_t news = c.news(), mallocs = c.mallocs();
  delete v;
  std::free(m);
  CHECK(news == 2);
  CHECK(mallocs == 1);  // operator new is counted apart (it calls __libc_malloc)
}

TEST_CASE("ServoCore: zero allocations over 20000 ticks of chunks, e-stops and bad input", "[alloc]") {
  gap::rt_log_start();
  const auto& model = gap::controller::testing::gap6();
  for (const char* ensemble : {"off", "on"}) {
    auto cfg = gap::controller::testing::default_config();
    cfg.ensemble = std::string(ensemble) == "on";
    gap::controller::ServoCore core(model, cfg);
    gap::arm_command_t cmd;
    core.prepare(&cmd);
    gap::controller::testing::FakeArm arm(model);
    arm.state.utime = 1000000;
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-0.1, 0.1);
    // Everything the loop will use, built before counting starts.
    std::vector<gap::action_chunk_t> chunks;
    for (int k = 0; k < 200; ++k) {
      chunks.push_back(gap::controller::testing::ee_chunk(0, k + 1, Eigen::Vector3d(0.35 + u(rng), u(rng), 0.3 + u(rng)), kDown));
      if (k % 7 == 3) chunks.back().position[2][1] = NAN;
    }
    gap::arm_state_t bad = arm.state;
    bad.q[0] = NAN;
    gap::estop_t on, off;
    on.engage = true;
    off.engage = false;
    core.tick(arm.state, &cmd);
    uint64_t news = 0, mallocs = 0;
    {
      Counting count;
      for (int k = 0; k < 20000; ++k) {
        if (k % 100 == 0) {
          auto& c = chunks[static_cast<size_t>(k / 100)];
          c.obs_utime = arm.state.utime;
          core.on_chunk(c);
        }
        if (k == 5000) core.on_estop(on);
        if (k == 5500) core.on_estop(off);
        arm.next(cmd);
        if (k % 777 == 0) {
          bad.utime = arm.state.utime;
          core.tick(bad, &cmd);
        } else {
          core.tick(arm.state, &cmd);
        }
      }
      news = count.news();
      mallocs = count.mallocs();
    }
    INFO("ensemble " << ensemble);
    CHECK(core.counters().ticks == 20001);
    CHECK(core.chunks().counters().accepted > 100);
    CHECK(news == 0);
    CHECK(mallocs == 0);
  }
}

TEST_CASE("ServoNode over memq: no operator new per tick (lockstep with a scripted arm)", "[alloc]") {
  gap::rt_log_start();
  const auto& model = gap::controller::testing::gap6();
  gap::LcmNode node("memq://");
  gap::controller::ServoNode servo(node, model, gap::controller::testing::default_config());
  gap::Publisher<gap::arm_state_t> state_pub(node, gap::channels::kArmState);
  gap::Publisher<gap::action_chunk_t> chunk_pub(node, gap::channels::kPolicyAction, 16384);
  gap::LatestSubscription<gap::arm_command_t> cmd_sub(node, gap::channels::kArmCommand);
  gap::controller::testing::FakeArm arm(model);
  arm.state.utime = 1000000;
  auto chunk = gap::controller::testing::ee_chunk(0, 0, Eigen::Vector3d(0.35, 0.05, 0.3), kDown);
  gap::arm_command_t cmd = servo.last_command();
  auto tick = [&](int k) {
    if (k % 100 == 0) {
      chunk.obs_utime = arm.state.utime;
      chunk.utime = arm.state.utime;
      chunk.position[0][0] = 0.35 + 0.0001 * (k % 1000);
      chunk_pub.publish(&chunk);
    }
    state_pub.publish(&arm.state);
    node.handle_pending();  // servo answers
    node.handle_pending();  // command arrives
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
  CHECK(news == 0);
}
