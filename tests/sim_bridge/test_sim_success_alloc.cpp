// The success predicate's release rule (mj_objectVelocity + the contact scan) allocates
// nothing: success() runs on the sim's real-time path (fill_sim_task). test_sim_alloc's
// random commands never reach it (their goal is never met), so it is counted here with the
// object released, at rest and in (pick_place) or out of its goal.
#include <catch2/catch.hpp>

#include <array>
#include <string>

#include "alloc_counter.hpp"
#include "sim_test_util.hpp"

using gap::arm_command_t;

TEST_CASE("success(), goal_reached() and object_released_at_rest() allocate nothing") {
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimWorld world(robot, gap::sim_bridge::testing::config().models_dir);
  gap::sim_task_t tm{};
  const auto hold = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, {0, 0, 0, 0, 0, 0}, 1.0);
  for (const auto& task : gap::sim_bridge::task_specs()) {
    INFO(task.name);
    gap::sim_bridge::ResetRequest r;
    r.task = task.name;
    r.seed = 5;
    world.reset(r);
    world.fill_sim_task(&tm);  // sizes the message for this task
    const bool placed = task.name == "pick_place";
    if (placed) {  // the cylinder resting inside the target circle: the whole predicate runs
      std::array<double, 3> t{};
      std::array<double, 4> q{};
      world.body_pose("target", &t, &q);
      world.set_body_pose("cylinder", {t[0], t[1], 0.03}, {1, 0, 0, 0});
    }
    bool released = false, success = false;
    gap::testing::AllocationCounter counting;
    for (int k = 0; k < 500; ++k) {
      world.set_command(hold);
      world.step();
      world.fill_sim_task(&tm);
      released = world.object_released_at_rest();
      success = world.success() && world.goal_reached();
    }
    CHECK(counting.total() == 0);
    CHECK(released);
    CHECK(success == placed);
    CHECK(tm.success == placed);
  }
}
