#include "gap/controller/servo_config.hpp"

namespace gap::controller {

void ServoConfig::bind(gap::ConfigSchema& s) {
  s.add("servo.robot", &robot, {}, "robot description (robot.toml; relative paths: to the config file)");
  s.add("servo.chunk.max_age_ms", &chunk_max_age_ms, 1.0, 10000.0,
        "reject chunks whose observation is older than this [ms]");
  s.add("servo.chunk.future_tolerance_ms", &chunk_future_tolerance_ms, 0.0, 1000.0,
        "reject chunks whose observation is further in the future than this [ms]");
  s.add("servo.chunk.expiry_margin_ms", &expiry_margin_ms, 0.0, 1000.0,
        "a chunk must cover now + this, else decelerate to a hold [ms]");
  s.add("servo.chunk.source_timeout_ms", &source_timeout_ms, 0.0, 10000.0,
        "no accepted chunk for this long while tracking: decelerate to a hold (0: follow the last chunk to its end) [ms]");
  s.add("servo.chunk.smoothing_ms", &smoothing_ms, 0.0, 200.0,
        "reference = the chunk's piecewise-linear path averaged over +-this window (0: cubic Hermite) [ms]");
  s.add("servo.chunk.ensemble", &ensemble, "ACT-style temporal ensembling over overlapping chunks");
  s.add("servo.chunk.ensemble_k", &ensemble_k, 0.0, 10.0,
        "ensembling weight exp(-k i), i = 0 for the oldest chunk covering a time");
  s.add("servo.watchdog_ms", &watchdog_ms, 1.0, 10000.0,
        "ARM_STATE silence (monotonic) that raises FAULT_STATE_TIMEOUT [ms]");
  s.add("servo.status_period_ms", &status_period_ms, 10.0, 10000.0, "SERVO_STATUS period [ms of ARM_STATE time]");
  s.add("servo.tick_budget_us", &tick_budget_us, 1.0, 100000.0, "tick compute time above this is an overrun [us]");
  s.add("servo.max_state_gap_ms", &max_state_gap_ms, 1.0, 10000.0,
        "larger ARM_STATE utime gaps re-synchronise from the measured joints [ms]");
  s.add("servo.limits.velocity_scale", &velocity_scale, 0.01, 1.0, "fraction of the URDF velocity limits used");
  s.add("servo.limits.acceleration_scale", &acceleration_scale, 0.01, 1.0,
        "fraction of the acceleration and jerk limits used");
  s.add("servo.limits.cartesian_scale", &cartesian_scale, 0.01, 1.0, "fraction of the Cartesian limits used");
  s.add("servo.ik.position_gain", &ik_position_gain, 0.0, 1000.0, "Cartesian position feedback [1/s]");
  s.add("servo.ik.orientation_gain", &ik_orientation_gain, 0.0, 1000.0, "orientation feedback [1/s]");
  s.add("servo.ik.damping", &ik_damping, 0.0, 10.0, "largest damped-least-squares damping");
  s.add("servo.ik.singular_threshold", &ik_singular_threshold, 0.0, 10.0,
        "damping ramps in below this smallest singular value of the Jacobian");
  s.add("servo.ik.posture_gain", &ik_posture_gain, 0.0, 100.0, "null-space pull toward the home posture [1/s]");
  s.add("servo.ik.limit_zone", &ik_limit_zone, 0.0, 1.0, "zone inside the soft limits where IK pushes away [rad]");
  s.add("servo.joint_gain", &joint_gain, 0.0, 1000.0, "joint-space chunk position feedback [1/s]");
  s.add("servo.lookahead_ms", &lookahead_ms, 0.0, 200.0, "sample the reference this far ahead [ms]");
  s.add("servo.gripper_rate", &gripper_rate, 0.0, 100.0, "gripper rate limit [1/s]; 0: the robot's max_rate");
  s.add("servo.estop.mode", &estop_mode, {"hold", "brake", "damping"},
        "hold: latch position now; brake: jerk-limited stop; damping: MODE_DAMPING");
  s.add("servo.estop.damping_kd", &estop_damping_kd, 1, kMaxJoints, 0.0, 1000.0,
        "damping per joint for estop.mode = damping (one value: all joints) [N m s/rad]");
  s.add("servo.command.mode", &command_mode, {"position", "impedance"},
        "position: MODE_POSITION q + dq; impedance: MODE_IMPEDANCE with kp, kd");
  s.add("servo.command.kp", &impedance_kp, 1, kMaxJoints, 0.0, 10000.0,
        "impedance stiffness per joint (one value: all joints) [N m/rad]");
  s.add("servo.command.kd", &impedance_kd, 1, kMaxJoints, 0.0, 1000.0,
        "impedance damping per joint (one value: all joints) [N m s/rad]");
  s.add("servo.realtime.enable", &realtime, "SCHED_FIFO + mlockall (+ CPU affinity)");
  s.add("servo.realtime.priority", &realtime_priority, 1, 99, "SCHED_FIFO priority");
  s.add("servo.realtime.cpu", &realtime_cpu, -1, 1023, "pin the servo thread to this CPU (-1: no pinning)");
  s.add("servo.realtime.required", &realtime_required, "exit if the OS refuses the real-time settings");
}

EstopMode ServoConfig::estop() const noexcept {
  if (estop_mode == "brake") return EstopMode::kBrake;
  if (estop_mode == "damping") return EstopMode::kDamping;
  return EstopMode::kHold;
}

CommandMode ServoConfig::command() const noexcept {
  return command_mode == "impedance" ? CommandMode::kImpedance : CommandMode::kPosition;
}

}  // namespace gap::controller
