#pragma once
/// @file dynamixel_backend.hpp
/// The bus work of gap-driver-serial: X-series Dynamixel servos (XM430, XL430, XM540, ...)
/// on one Protocol 2.0 serial bus. Each cycle: one SYNC WRITE of the goals (goal position
/// in position control, goal current in current control: there the MIT law
/// tau = kp (q* - q) + kd (dq* - dq) + tau_ff is evaluated here, at the bus rate), then one
/// SYNC READ of present current, velocity and position (10 bytes a servo). A servo whose
/// status does not come or fails its CRC is read again on its own, up to `retries` times.
/// A status packet with the alert bit makes the backend read that servo's Hardware Error
/// Status (address 70) into ActuatorFeedback::error. clear_errors() REBOOTs the servos that
/// reported one (the only way to clear it).
///
/// The gripper (if any) is the last servo: current-based position control with its
/// goal current at the configured limit, so it squeezes an object with bounded force.
///
/// Position control cannot take a torque, so the MIT law's damping (a joint command with
/// kp = 0 and kd > 0: DAMPING) cannot be tau = -kd dq there. The most a position-mode servo
/// can do is to give up its stiffness: the backend writes Position P / I Gain =
/// damping_p_gain / 0 and D Gain = damping_d_gain while a joint is commanded so, and the
/// position gains (position_p/i/d_gain, written before every torque-on) as soon as it is
/// not. With P = 0 the servo drives its motor at about zero PWM: it brakes the motion
/// (winding and gearbox losses, plus D) and does not pull a push back, but neither can it
/// hold the arm's weight (gravity compensation needs current control).

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gap/drivers/backend.hpp"
#include "gap/drivers/dynamixel_protocol.hpp"
#include "gap/drivers/transport.hpp"

namespace gap::drivers {

/// How the joints are controlled.
enum class DxlControl : uint8_t {
  kPosition,  ///< operating mode 3: goal position, the servo's own PID (kp / kd unused)
  kCurrent,   ///< operating mode 0: goal current from the MIT law evaluated by the driver
};

struct DxlServo {
  uint8_t id = 1;
  double torque_constant = 1.5;  ///< [N m / A] at the output (current mode; reported tau)
  double current_limit = 2.0;    ///< [A] goal currents are clamped to this
};

/// Position P / I / D Gain register values (X series units).
struct DxlGains {
  uint16_t p = 800, i = 0, d = 0;  ///< the X-series factory defaults
};

struct DynamixelBackendConfig {
  std::vector<DxlServo> servos;      ///< joints in robot order, then the gripper if any
  bool has_gripper = false;
  DxlControl control = DxlControl::kPosition;
  bool configure = true;             ///< write operating modes / gripper current limit on power_on
  int64_t reply_timeout_us = 3000;   ///< sync read: wait this long for all status packets
  int64_t retry_timeout_us = 1000;   ///< single read after a timeout / CRC error
  int retries = 1;                   ///< re-reads per servo and cycle
  int temperature_every = 100;       ///< read Present Temperature every N cycles (0: never)
  DxlGains position_gains{};         ///< position control: the joints' gains when holding / tracking
  DxlGains damping_gains{0, 0, 0};   ///< position control: while damping (i is always 0)
};

class DynamixelBackend final : public Backend {
 public:
  /// @throws std::invalid_argument on an empty list, more than kMaxActuators servos or
  ///         duplicate ids.
  DynamixelBackend(std::unique_ptr<SerialPort> port, DynamixelBackendConfig config);

  int num_actuators() const noexcept override { return static_cast<int>(config_.servos.size()); }
  void power_on(ActuatorFeedback* fb, BusReport* report) noexcept override;
  void engage(const ActuatorCommand* hold, BusReport* report) noexcept override;
  void power_off(ActuatorFeedback* fb, BusReport* report) noexcept override;
  void exchange(const ActuatorCommand* cmd, bool powered, ActuatorFeedback* fb,
                BusReport* report) noexcept override;
  void clear_errors(BusReport* report) noexcept override;
  const char* kind() const noexcept override { return "serial"; }
  /// Position control: POSITION, IMPEDANCE (its q; the servo's own gains) and DAMPING (hold).
  /// Current control: every mode.
  bool supports_mode(int8_t mode) const noexcept override;
  std::string bus_name() const override { return port_->path(); }

  /// Ping one servo. @return its model number, or -1 if it did not answer.
  int ping(uint8_t id) noexcept;
  /// Bytes on the wire of one cycle (sync write + sync read + all status packets) at the
  /// configured control: for the theoretical bus-time limit.
  size_t cycle_wire_bytes() const noexcept;

 private:
  enum class Wait : uint8_t { kBytes, kDeadline, kIoError };
  /// Flush stale input, reset the parser, write one packet. @return false on an I/O error.
  bool send_packet(const uint8_t* packet, size_t size, BusReport* r) noexcept;
  /// Read what arrives before `deadline` into rx_ (*got bytes; time blocked -> wait_us).
  Wait wait_bytes(int64_t deadline, size_t* got, BusReport* r) noexcept;
  /// Send `size` bytes and wait for one status packet from `id`. @return true with *out set.
  bool transact(const uint8_t* packet, size_t size, uint8_t id, int64_t timeout_us,
                dxl::Packet* out, BusReport* r) noexcept;
  bool write1(uint8_t id, uint16_t address, uint32_t value, size_t bytes, BusReport* r) noexcept;
  /// write1 unless the register already holds `value` (EEPROM wear).
  bool ensure(uint8_t id, uint16_t address, uint32_t value, size_t bytes, BusReport* r) noexcept;
  void read_temperatures(BusReport* r) noexcept;
  void sync_write(uint16_t address, uint16_t length, const uint8_t* data, size_t count,
                  size_t first, BusReport* r) noexcept;
  /// The one sync-read routine: SYNC READ `length` bytes at `address` of every servo and
  /// collect their status packets until all came or reply_timeout_us passed. accept(i, packet)
  /// takes servo i's status (false: not usable, e.g. too short); got[i] says who answered.
  /// @return false on an I/O error.
  template <class Accept>
  bool sync_read(uint16_t address, uint16_t length, bool* got, BusReport* r, Accept accept) noexcept;
  int index_of(uint8_t id) const noexcept;
  void decode_state(int index, const uint8_t* p, ActuatorFeedback* fb) noexcept;
  /// Servo i's state block (present current, velocity, position) into fb[i], if usable.
  bool take_state(int i, const dxl::Packet& p, ActuatorFeedback* fb) noexcept;
  void read_state(ActuatorFeedback* fb, BusReport* r) noexcept;
  void retry_missing(ActuatorFeedback* fb, BusReport* r) noexcept;
  void read_alerts(ActuatorFeedback* fb, BusReport* r) noexcept;
  /// Position control: the joints' P / I / D gains for this cycle's commands (written only
  /// when one changes).
  void write_gains(const ActuatorCommand* cmd, bool force, BusReport* r) noexcept;

  std::unique_ptr<SerialPort> port_;
  DynamixelBackendConfig config_;
  int n_ = 0;
  int joints_ = 0;
  bool engaged_ = false;
  uint8_t ids_[kMaxActuators] = {};
  uint8_t tx_[512] = {};
  uint8_t rx_[512] = {};
  uint8_t data_[kMaxActuators * 6] = {};
  dxl::PacketParser parser_;
  bool got_[kMaxActuators] = {};
  bool alert_[kMaxActuators] = {};
  int32_t hw_error_[kMaxActuators] = {};
  ActuatorFeedback last_[kMaxActuators] = {};
  double temperature_[kMaxActuators] = {};
  int cycles_since_temperature_ = 0;
  bool damping_[kMaxActuators] = {};  // a joint's damping gains are in place
};

}  // namespace gap::drivers
