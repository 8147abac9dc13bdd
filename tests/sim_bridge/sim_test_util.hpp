#pragma once
// Shared helpers of the sim_bridge tests.
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>

#include <array>
#include <string>

#include "gap/common/robot_model.hpp"
#include "gap/sim_bridge/sim_node.hpp"
#include "gap/sim_bridge/world.hpp"

namespace gap::sim_bridge::testing {

inline gap::RobotModel robot() { return gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml"); }

/// A config for tests: no cameras, lockstep.
inline gap::sim_bridge::SimConfig config() {
  gap::sim_bridge::SimConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  c.models_dir = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models";
  c.camera.enabled = false;
  return c;
}

/// A well-formed command of `mode` with every array sized for 6 joints.
inline gap::arm_command_t command(int8_t mode, const std::array<double, 6>& q = {}, double gripper = 1.0) {
  gap::arm_command_t c{};
  c.mode = mode;
  c.num_joints = 6;
  c.q.assign(q.begin(), q.end());
  c.dq.assign(6, 0.0);
  c.tau.assign(6, 0.0);
  c.kp.assign(6, 0.0);
  c.kd.assign(6, 0.0);
  c.gripper = gripper;
  return c;
}

}  // namespace gap::sim_bridge::testing
