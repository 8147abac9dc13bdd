#pragma once
/// @file teleop_config.hpp
/// gap-teleop's configuration (config/teleop.toml, keys under `teleop.`; docs/teleop.md).

#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/teleop/evdev_device.hpp"
#include "gap/teleop/keyboard_device.hpp"

namespace gap::teleop {

struct TeleopConfig {
  std::string input = "keyboard";  ///< keyboard | evdev
  std::string clock = "monotonic"; ///< monotonic | arm_state (lockstep: ARM_STATE utime is the clock)
  double rate_hz = 10.0;           ///< chunk rate; chunk dt = 1 / rate_hz
  int horizon = 9;                 ///< steps per chunk
  double linear_speed = 0.10;      ///< [m/s] at full deflection
  double angular_speed = 0.6;      ///< [rad/s] at full deflection
  double gripper_speed = 1.0;      ///< [1/s] opening rate of a gripper axis at full deflection
  /// Per command axis (vx vy vz wx wy wz) factor on the operator's command: workspace
  /// scaling, 0 locks an axis (e.g. roll and pitch for top-down tasks).
  std::vector<double> axis_scale = {1, 1, 1, 1, 1, 1};
  std::string linear_frame = "base";   ///< base | tool: the frame of the linear command
  std::string angular_frame = "base";  ///< base | tool
  double max_lead_m = 0.03;    ///< the integrated target stays within this of the measured tool [m]
  double max_lead_rad = 0.3;   ///< and within this angle [rad]
  double deadman_timeout_s = 0.6;   ///< no accepted input event this long: no more chunks
  bool held_button_is_input = true; ///< a held deadman button (evdev) counts as input
  bool stop_chunk = true;      ///< on disengaging, one chunk holding the current target
  double state_timeout_ms = 200;   ///< (monotonic clock) no chunks from an ARM_STATE older than this
  bool exit_at_end = true;     ///< exit when a replay / input stream ends
  std::string source = "teleop";   ///< POLICY_ACTION.source
  // Episode marking.
  std::string task;                ///< EPISODE.task ("" : SIM_TASK's task when available)
  std::string placement = "id";    ///< EPISODE.placement (SIM_TASK's when available)
  int64_t first_episode = 0;       ///< number of the first episode
  bool use_sim_task = true;        ///< take task / seed / placement from SIM_TASK when it is published

  KeyboardConfig keyboard;
  EvdevConfig evdev;

  void bind(gap::ConfigSchema& schema);
};

}  // namespace gap::teleop
