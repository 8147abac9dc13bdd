// The sim step path allocates nothing after start-up: counted with the replaced global
// allocation functions of gap_alloc_counter, per thread (LCM's receive thread is not ours).
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdlib>
#include <new>
#include <string>

#include "gap/common/channels.hpp"
#include "alloc_counter.hpp"
#include "sim_test_util.hpp"

// news + mallocs of this thread while alive.
struct Counting {
  gap::testing::AllocationCounter counter;
  uint64_t count() const { return counter.total(); }
};

using gap::arm_command_t;

TEST_CASE("the counter sees allocations") {
  Counting c;
  auto* v = new std::string(100, 'x');
  delete v;
  CHECK(c.count() >= 1);
}

TEST_CASE("SimWorld: set_command + step + fill_arm_state + fill_sim_task allocate nothing") {
  const auto robot = gap::sim_bridge::testing::robot();
  for (const auto& task : gap::sim_bridge::task_specs()) {
    gap::sim_bridge::SimWorld world(robot, gap::sim_bridge::testing::config().models_dir);
    gap::sim_bridge::ResetRequest r;
    r.task = task.name;
    world.reset(r);
    gap::arm_state_t st{};
    gap::sim_task_t tm{};
    world.fill_arm_state(&st);
    world.fill_sim_task(&tm);
    std::vector<arm_command_t> cmds;
    for (int8_t mode = 0; mode <= 4; ++mode) cmds.push_back(gap::sim_bridge::testing::command(mode, {0.1, 0.2, 0.1, 0, 0.3, 0}, 0.2));
    cmds.push_back(gap::sim_bridge::testing::command(0, {9, 9, 9, 9, 9, 9}, 3.0));  // clamped
    auto nan = gap::sim_bridge::testing::command(0);
    nan.q[1] = std::nan("");
    cmds.push_back(nan);  // rejected
    Counting counting;
    for (int k = 0; k < 7000; ++k) {
      world.set_command(cmds[static_cast<size_t>(k / 1000)]);
      world.step();
      world.fill_arm_state(&st);
      if (k % 100 == 0) {
        world.fill_sim_task(&tm);
        (void)world.success();
      }
    }
    const uint64_t n = counting.count();
    INFO(task.name);
    CHECK(n == 0);
  }
}

TEST_CASE("SimNode over udpm: publish ARM_STATE, receive ARM_COMMAND, step: no allocation") {
  // udpm (what a deployed gap-sim uses) on a private port; LCM's memq provider copies each
  // message with malloc inside LCM, which is not the sim's code path.
  const std::string url = "udpm://239.255.76.67:" + std::to_string(20000 + getpid() % 20000) + "?ttl=0";
  std::unique_ptr<gap::LcmNode> node;
  try {
    node = std::make_unique<gap::LcmNode>(url);
  } catch (const std::exception& e) {
    WARN("udpm unavailable here, skipping: " << e.what());
    return;
  }
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimNode sim(*node, robot, gap::sim_bridge::testing::config());
  gap::Publisher<arm_command_t> pub(*node, gap::channels::kArmCommand);
  auto cmd = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, {0.1, 0.1, 0.1, 0, 0, 0});
  auto tick = [&](bool answer) {
    sim.publish();
    if (answer) {
      cmd.state_seq = sim.state_seq();
      pub.publish(&cmd);
    }
    for (int i = 0; i < 200 && !sim.command_ready(); ++i) node->handle_for(5);
    sim.advance();
    return sim.command_ready();
  };
  // Warm-up: the first messages size LCM's and our buffers.
  int answered = 0;
  for (int k = 0; k < 300; ++k) answered += tick(true) ? 1 : 0;
  if (answered < 290) {
    WARN("udpm loopback does not deliver here (" << answered << "/300), skipping");
    return;
  }
  uint64_t allocations = 0;
  int answered_counted = 0;
  for (int k = 0; k < 2000; ++k) {
    sim.publish();
    cmd.state_seq = sim.state_seq();
    pub.publish(&cmd);  // the servo's side: not counted
    Counting counting;
    for (int i = 0; i < 200 && !sim.command_ready(); ++i) node->handle_for(5);
    answered_counted += sim.command_ready() ? 1 : 0;
    sim.advance();
    sim.publish();  // counted: ARM_STATE encode + send, SIM_TASK every 100 ticks
    allocations += counting.count();
    cmd.state_seq = sim.state_seq();
    pub.publish(&cmd);
    node->handle_for(5);
    sim.advance();
  }
  CHECK(answered_counted > 1900);
  CHECK(allocations == 0);
}
