#pragma once
/// @file backend.hpp
/// The contract between the safety state machine (ArmDriver, arm_driver.hpp) and the bus
/// work of one driver (CanBackend, DynamixelBackend, a test's loopback): what one actuator
/// reports and is told in one cycle, what happened on the bus, and the Backend interface.
/// A backend includes this header only, never the state machine.
///
/// Real-time contract: every Backend call happens in the driver's cycle thread and must not
/// allocate, block beyond its deadlines, or throw; log only through gap::rt_log.

#include <cstdint>
#include <limits>
#include <string>

#include "gap/common/robot_model.hpp"

namespace gap::drivers {

/// Most actuators one driver handles (joints + gripper).
inline constexpr int kMaxActuators = kMaxJoints + 1;

/// What one actuator reported in one cycle, in the actuator's frame (SI units).
struct ActuatorFeedback {
  bool valid = false;   ///< a reply arrived and decoded this cycle
  double q = 0.0;       ///< [rad]
  double dq = 0.0;      ///< [rad/s]
  double tau = 0.0;     ///< [N m]
  int32_t error = 0;    ///< actuator's own error code (0 = none)
  double temperature = std::numeric_limits<double>::quiet_NaN();  ///< [deg C]
};

/// One actuator command in the actuator's frame, MIT semantics:
/// tau = kp (q - q_meas) + kd (dq - dq_meas) + tau_ff. Backends that run position control
/// in the servo (Dynamixel position mode) use q as the goal.
struct ActuatorCommand {
  double q = 0.0;
  double dq = 0.0;
  double kp = 0.0;
  double kd = 0.0;
  double tau = 0.0;
};

/// What happened on the bus in one backend call (counts of this call only).
struct BusReport {
  int tx_frames = 0;     ///< frames / packets sent
  int rx_frames = 0;     ///< frames / packets received
  int error_frames = 0;  ///< CAN error frames
  int crc_errors = 0;    ///< serial packets with a bad CRC (or corrupt CAN payload)
  int retries = 0;       ///< serial re-reads after a timeout or CRC error
  int timeouts = 0;      ///< replies that did not come
  bool bus_off = false;  ///< controller went bus-off
  bool io_error = false; ///< transport failed (peer gone, device unplugged)
  double wait_us = 0.0;  ///< time spent blocked waiting for replies (bench: driver share)
};

/// Frame counters since start (DRIVER_STATUS): every BusReport goes through absorb().
struct BusTotals {
  int64_t tx_frames = 0;
  int64_t rx_frames = 0;
  int64_t error_frames = 0;
  int64_t crc_errors = 0;
  int64_t retries = 0;

  void absorb(const BusReport& r) noexcept {
    tx_frames += r.tx_frames;
    rx_frames += r.rx_frames;
    error_frames += r.error_frames;
    crc_errors += r.crc_errors;
    retries += r.retries;
  }
};

/// The bus work of one driver. All calls happen in the driver's cycle thread and must not
/// allocate, block beyond their deadlines, or throw.
class Backend {
 public:
  virtual ~Backend() = default;
  /// Number of actuators (joints, then the gripper if any).
  virtual int num_actuators() const noexcept = 0;
  /// Make the actuators answer while staying limp under zero-gain commands (CAN: enter motor
  /// mode; Dynamixel: torque stays off, the state is read anyway). Feedback of the switching
  /// replies (if any) goes to fb.
  virtual void power_on(ActuatorFeedback* fb, BusReport* report) noexcept = 0;
  /// About to apply gains for the first time since power_on(): hold at hold[0..n) (actuator
  /// frame). Dynamixel: goal position = hold, then torque on. CAN: nothing to do.
  virtual void engage(const ActuatorCommand* hold, BusReport* report) noexcept = 0;
  /// Switch the power stage off (best effort; the bus may be gone).
  virtual void power_off(ActuatorFeedback* fb, BusReport* report) noexcept = 0;
  /// One bus cycle: if powered, send cmd[0..n); collect every actuator's state into fb
  /// (fb[i].valid = false where nothing arrived before the reply deadline).
  virtual void exchange(const ActuatorCommand* cmd, bool powered, ActuatorFeedback* fb,
                        BusReport* report) noexcept = 0;
  /// Clear actuator-side latched errors (Damiao clear-error frame, Dynamixel reboot).
  virtual void clear_errors(BusReport* report) noexcept = 0;
  /// "can" or "serial" (driver_status_t.driver).
  virtual const char* kind() const noexcept = 0;
  /// Whether the actuators can carry out an arm_command_t mode (MODE_*): commands in other
  /// modes are rejected, not silently reinterpreted. Default: all of them.
  virtual bool supports_mode(int8_t /*mode*/) const noexcept { return true; }
  /// Bus name for DRIVER_STATUS ("can0", "unix:/tmp/x.sock", "/dev/ttyUSB0").
  virtual std::string bus_name() const = 0;
};

}  // namespace gap::drivers
