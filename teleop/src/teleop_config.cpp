#include "gap/teleop/teleop_config.hpp"

namespace gap::teleop {

void TeleopConfig::bind(gap::ConfigSchema& s) {
  s.add("teleop.input", &input, {"keyboard", "evdev", "leader"},
        "input device: a terminal keyboard, evdev (gamepad, SpaceMouse, recorded file), or a leader arm");
  s.add("teleop.clock", &clock, {"monotonic", "arm_state"},
        "monotonic: the machine's clock; arm_state: ARM_STATE utime (lockstep simulation, replays)");
  s.add("teleop.rate_hz", &rate_hz, 1.0, 50.0, "chunk rate [Hz]; the chunk's dt is 1 / rate_hz");
  s.add("teleop.horizon", &horizon, 1, 64, "steps per chunk (the servo follows a silent teleop this long)");
  s.add("teleop.linear_speed", &linear_speed, 0.0, 1.0, "tool speed at full deflection [m/s] (the servo's limits still apply)");
  s.add("teleop.angular_speed", &angular_speed, 0.0, 5.0, "tool rotation speed at full deflection [rad/s]");
  s.add("teleop.gripper_speed", &gripper_speed, 0.0, 20.0, "gripper opening rate of a gripper axis at full deflection [1/s]");
  s.add("teleop.axis_scale", &axis_scale, 6, 6, 0.0, 1.0,
        "factor per command axis vx vy vz wx wy wz (workspace scaling; 0 locks an axis)");
  s.add("teleop.linear_frame", &linear_frame, {"base", "tool"}, "frame of the linear command");
  s.add("teleop.angular_frame", &angular_frame, {"base", "tool"}, "frame of the angular command");
  s.add("teleop.max_lead_m", &max_lead_m, 0.001, 0.5, "the integrated target stays within this of the measured tool [m]");
  s.add("teleop.max_lead_rad", &max_lead_rad, 0.01, 3.0, "and within this angle of it [rad]");
  s.add("teleop.deadman_timeout_s", &deadman_timeout_s, 0.05, 10.0, "no accepted input event this long: no more chunks [s]");
  s.add("teleop.held_button_is_input", &held_button_is_input,
        "a held deadman button counts as input (evdev reports its release; a still hand sends nothing)");
  s.add("teleop.stop_chunk", &stop_chunk, "on disengaging, publish one chunk that holds the current target");
  s.add("teleop.joint_sync_tolerance_rad", &joint_sync_tolerance_rad, 0.001, 3.2,
        "joint targets (leader arm): engage only once every joint is within this of the follower's [rad]");
  s.add("teleop.state_timeout_ms", &state_timeout_ms, 1.0, 10000.0, "(monotonic clock) no chunks from an older ARM_STATE [ms]");
  s.add("teleop.exit_at_end", &exit_at_end, "exit when a replay or input stream ends");
  s.add("teleop.source", &source, {}, "POLICY_ACTION.source");
  s.add("teleop.episode.task", &task, {}, "EPISODE.task (\"\": SIM_TASK's task when published)");
  s.add("teleop.episode.placement", &placement, {}, "EPISODE.placement (SIM_TASK's when published)");
  s.add("teleop.episode.first", &first_episode, 0, int64_t{1} << 40, "number of the first episode");
  s.add("teleop.episode.use_sim_task", &use_sim_task, "take task, seed and placement from SIM_TASK when it is published");
  keyboard.bind(s, "teleop.keyboard.");
  evdev.bind(s, "teleop.evdev.");
  leader.bind(s, "teleop.leader.");
}

void LeaderArmConfig::bind(gap::ConfigSchema& s, const std::string& p) {
  s.add(p + "port", &port, {}, "serial device of the leader chain (/dev/serial/by-id/..., a pty)");
  s.add(p + "baud", &baud, 9600, 4500000, "bit/s");
  s.add(p + "ids", &ids, 1, 16, 1.0, 252.0, "servo ids in the follower's joint order");
  s.add(p + "gripper_id", &gripper_id, 0, 252, "servo id of the leader's gripper (0: none)");
  s.add(p + "direction", &direction, 0, 16, -1.0, 1.0, "+1 / -1 per joint (empty: all +1)");
  s.add(p + "zero_offset", &zero_offset, 0, 16, -7.0, 7.0, "leader angle of follower joint zero [rad] (empty: 0)");
  s.add(p + "gripper_closed_rad", &gripper_closed_rad, -7.0, 7.0, "leader gripper angle read as closed [rad]");
  s.add(p + "gripper_open_rad", &gripper_open_rad, -7.0, 7.0, "leader gripper angle read as open [rad]");
  s.add(p + "read_period_ms", &read_period_ms, 1.0, 100.0, "read the chain at most this often [ms]");
  s.add(p + "reply_timeout_ms", &reply_timeout_ms, 0.5, 50.0, "wait this long for the servos' replies [ms]");
  s.add(p + "keyboard_marks", &keyboard_marks,
        "episode marks (b y n u q) from the terminal's keyboard beside the leader (teleop.keyboard.device)");
}

}  // namespace gap::teleop
