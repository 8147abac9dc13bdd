#pragma once
/// @file teleop_config.hpp
/// gap-teleop's configuration (config/teleop.toml, keys under `teleop.`; docs/teleop.md).

#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/teleop/evdev_device.hpp"
#include "gap/teleop/keyboard_device.hpp"

namespace gap::teleop {

/// A leader arm: a second Dynamixel chain read with torque off (gap::teleop_leader's device).
/// Follower joint i = direction[i] (leader angle - zero_offset[i]).
struct LeaderArmConfig {
  std::string port;                             ///< serial device (/dev/serial/by-id/..., a pty)
  int baud = 1000000;
  std::vector<double> ids = {1, 2, 3, 4, 5, 6};  ///< servo ids in the follower's joint order
  int gripper_id = 0;                           ///< servo id of the leader's gripper / trigger (0: none)
  std::vector<double> direction;                ///< +1 / -1 per joint (empty: all +1)
  std::vector<double> zero_offset;              ///< [rad] per joint (empty: all 0)
  double gripper_closed_rad = -0.5;             ///< leader gripper angle read as closed (0)
  double gripper_open_rad = 0.5;                ///< and as open (1)
  double read_period_ms = 5.0;                  ///< read the chain at most this often
  double reply_timeout_ms = 3.0;
  bool keyboard_marks = true;                   ///< episode marks from this terminal's keyboard beside the leader
  void bind(gap::ConfigSchema& schema, const std::string& prefix);
};

struct TeleopConfig {
  std::string input = "keyboard";  ///< keyboard | evdev | leader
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
  /// Joint targets (leader arm): engage only once every joint is within this of the follower's.
  double joint_sync_tolerance_rad = 0.15;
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
  LeaderArmConfig leader;

  void bind(gap::ConfigSchema& schema);
};

}  // namespace gap::teleop
