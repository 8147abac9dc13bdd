#pragma once
/// @file servo_config.hpp
/// Configuration of gap-servo (keys under "servo." in config/servo.toml; docs/controller.md).

#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/robot_model.hpp"

namespace gap::controller {

/// What the servo does while ESTOP is engaged.
enum class EstopMode {
  kHold,     ///< latch the commanded position at once, zero velocity (MODE_POSITION)
  kBrake,    ///< decelerate at the joint limits (jerk-limited) to a hold
  kDamping,  ///< MODE_DAMPING with estop_damping_kd: the receiver applies tau = -kd dq
};

/// Which ARM_COMMAND mode the servo publishes while it controls the arm.
enum class CommandMode {
  kPosition,   ///< MODE_POSITION: q and dq (feedforward); the receiver applies its own PD
  kImpedance,  ///< MODE_IMPEDANCE: q, dq plus kp/kd from the configuration (CAN MIT actuators)
};

/// Every knob of the servo. Defaults are the values of config/servo.toml.
struct ServoConfig {
  std::string robot = gap::default_robot_path();  ///< robot description (robot.toml)

  // Chunks (POLICY_ACTION).
  double chunk_max_age_ms = 500.0;       ///< reject chunks whose observation is older than this
  double chunk_future_tolerance_ms = 20.0;  ///< reject chunks stamped further in the future
  double expiry_margin_ms = 0.0;         ///< chunk must cover now + margin, else decelerate to hold
  double source_timeout_ms = 300.0;      ///< no accepted chunk for this long while tracking: the policy is
                                         ///< gone, decelerate to hold (0: follow the last chunk to its end)
  double smoothing_ms = 40.0;            ///< reference = chunk path averaged over +-this (0: cubic Hermite)
  bool ensemble = false;                 ///< ACT-style temporal ensembling over overlapping chunks
  double ensemble_k = 0.5;               ///< ACT weight exp(-k i), i = 0 for the oldest chunk covering a time

  // Loop.
  double watchdog_ms = 50.0;             ///< ARM_STATE silence (monotonic) that raises a fault
  double status_period_ms = 100.0;       ///< SERVO_STATUS period in ARM_STATE time
  double tick_budget_us = 250.0;         ///< compute time above this counts as an overrun
  double max_state_gap_ms = 20.0;        ///< a larger ARM_STATE utime gap re-initialises from the measured state

  // Limits (fractions of the robot description's).
  double velocity_scale = 1.0;           ///< fraction of the URDF joint velocity limits used
  double acceleration_scale = 1.0;       ///< fraction of the acceleration and jerk limits used
  double cartesian_scale = 1.0;          ///< fraction of the Cartesian limits used

  // Differential IK and tracking.
  double ik_position_gain = 25.0;        ///< [1/s] Cartesian position error feedback
  double ik_orientation_gain = 25.0;     ///< [1/s] orientation error feedback
  double ik_damping = 0.05;              ///< largest damped-least-squares damping (near singularities)
  double ik_singular_threshold = 0.02;   ///< damping ramps in below this smallest singular value of J
  double ik_posture_gain = 0.5;          ///< [1/s] null-space pull toward the home posture
  double ik_limit_zone = 0.15;           ///< [rad] zone inside the soft limits where IK pushes away
  double joint_gain = 25.0;              ///< [1/s] joint-space chunk position feedback
  double lookahead_ms = 0.0;             ///< sample the reference this far ahead (actuator lag)
  double gripper_rate = 0.0;             ///< [1/s] gripper rate limit; 0: the robot's max_rate

  // Safety.
  std::string estop_mode = "hold";       ///< hold | brake | damping
  std::vector<double> estop_damping_kd = {2.0};  ///< [N m s/rad] per joint (one value: all joints)

  // Command.
  std::string command_mode = "position";  ///< position | impedance
  std::vector<double> impedance_kp = {100.0};  ///< [N m/rad] per joint (one value: all joints)
  std::vector<double> impedance_kd = {4.0};    ///< [N m s/rad] per joint (one value: all joints)

  // Real time (applied by the gap-servo main).
  bool realtime = false;                 ///< SCHED_FIFO + mlockall (+ affinity)
  int realtime_priority = 80;            ///< SCHED_FIFO priority
  int realtime_cpu = -1;                 ///< pin to this CPU (-1: no pinning)
  bool realtime_required = false;        ///< exit if the OS refuses real-time settings

  /// Binds every field to `schema` under the "servo." prefix (ranges, help).
  void bind(gap::ConfigSchema& schema);

  /// Parsed estop_mode (valid after a successful schema load).
  EstopMode estop() const noexcept;
  /// Parsed command_mode.
  CommandMode command() const noexcept;
};

}  // namespace gap::controller
