#pragma once
/// @file driver_config.hpp
/// Configuration of gap-driver-can (config/driver-can.toml) and gap-driver-serial
/// (config/driver-serial.toml): the structs, their gap::ConfigSchema bindings, and factories
/// that check the values against the robot description and build a ready ArmDriver.
/// Every check failure is a gap::ConfigError naming the key (exit code 2 in the mains).

#include <memory>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/drivers/arm_driver.hpp"
#include "gap/drivers/transport.hpp"

namespace gap::drivers {

/// Keys under [safety], shared by both drivers.
struct SafetyConfig {
  double rate_hz = 1000.0;
  double command_expiry_ms = 50.0;
  int probe_cycles = 20;
  double probe_timeout_s = 0.5;
  double ramp_s = 1.0;
  double stop_damping_s = 0.5;
  double max_position_error = 0.3;
  double stall_s = 0.5;
  int missing_limit = 5;
  bool auto_enable = true;
  double status_hz = 10.0;
};

/// Keys under [gravity], shared by both drivers.
struct GravityConfig {
  std::string compensation = "auto";            ///< auto | on | off
  std::vector<double> vector = {0.0, 0.0, -9.81};  ///< [m/s^2] base frame
  double payload_mass = 0.0;                     ///< [kg] at the tip
  std::vector<double> payload_com = {0.0, 0.0, 0.0};  ///< [m] tip frame
};

/// Keys under [realtime].
struct RealtimeConfig {
  bool enable = false;
  int priority = 80;
  int cpu = -1;
};

/// Per-joint arrays under [joints] shared by both drivers (one entry per robot joint).
struct JointArrays {
  std::vector<double> direction;    ///< +1 / -1 (empty: all +1)
  std::vector<double> zero_offset;  ///< [rad] (empty: all 0)
  std::vector<double> kp;           ///< position-mode / hold stiffness
  std::vector<double> kd;           ///< position-mode / hold damping
  std::vector<double> damping_kd;   ///< damping-hold gain
  std::vector<double> max_kp;       ///< impedance gains clamped to these
  std::vector<double> max_kd;
};

struct CanDriverConfig {
  std::string transport = "unix:/tmp/gap-emu-can.sock";  ///< can:IFACE | unix:PATH, comma-separated for several buses
  std::string robot;                                      ///< robot.toml ("" = default)
  int reply_timeout_us = 800;
  SafetyConfig safety;
  GravityConfig gravity;
  RealtimeConfig realtime;
  JointArrays joints;
  std::vector<double> can_id;                ///< [joints] can_id
  std::vector<double> master_id;             ///< [joints] master_id (reply ids; empty = 0)
  std::vector<double> bus;                   ///< [joints] bus: index into the transports (empty = 0)
  std::vector<std::string> model;            ///< [joints] model: one name, or one per joint
  double custom_p_max = 12.5, custom_v_max = 50.0, custom_t_max = 18.0;
  double custom_kp_max = 500.0, custom_kd_max = 5.0;
  std::string custom_layout = "cubemars";
  bool gripper = false;
  int gripper_can_id = 7;
  int gripper_master_id = 0;
  int gripper_bus = 0;
  std::string gripper_model = "AK60-6";
  double gripper_closed = 0.0, gripper_open = 1.0, gripper_kp = 5.0, gripper_kd = 0.2;
};

struct SerialDriverConfig {
  std::string port = "/tmp/gap-emu-dynamixel";  ///< tty or pty path
  int baud = 4000000;
  bool rs485 = false;
  std::string robot;
  std::string control = "position";           ///< position | current
  bool configure_servos = true;
  std::vector<double> position_gains = {800, 0, 0};  ///< [servo] position_gains: P, I, D (position control)
  std::vector<double> damping_gains = {0, 0};        ///< [servo] damping_gains: P, D while damping
  int reply_timeout_us = 3000;
  int retry_timeout_us = 1000;
  int retries = 1;
  SafetyConfig safety;
  GravityConfig gravity;
  RealtimeConfig realtime;
  JointArrays joints;
  std::vector<double> id;                     ///< [joints] id
  std::vector<double> torque_constant;        ///< [N m/A] (empty: 1.5 each)
  std::vector<double> current_limit;          ///< [A] (empty: 2.0 each)
  bool gripper = true;
  int gripper_id = 7;
  double gripper_closed = -0.5, gripper_open = 0.5;  ///< [rad] servo angle at opening 0 / 1
  double gripper_current_limit = 0.5;                 ///< [A]
};

/// Declare the keys of each config on a schema (defaults = the structs' current values).
void bind_can_config(ConfigSchema& schema, CanDriverConfig* config);
void bind_serial_config(ConfigSchema& schema, SerialDriverConfig* config);

/// Check the loaded values against the robot description and build the driver. The
/// transport is opened from the config unless one is passed in (tests: a socketpair end).
/// @param source file name for error messages.
/// @throws ConfigError naming the key; TransportError if the bus cannot be opened.
std::unique_ptr<ArmDriver> make_can_driver(const CanDriverConfig& config, const RobotModel& model,
                                           const std::string& source,
                                           std::vector<std::unique_ptr<CanTransport>> transports = {});
/// The same with one transport handed in (tests).
std::unique_ptr<ArmDriver> make_can_driver(const CanDriverConfig& config, const RobotModel& model,
                                           const std::string& source, std::unique_ptr<CanTransport> transport);
std::unique_ptr<ArmDriver> make_serial_driver(const SerialDriverConfig& config,
                                              const RobotModel& model, const std::string& source);

/// The robot description a config names ("" = gap::default_robot_path()), resolved
/// against the config's directory. @throws RobotModelError.
RobotModel load_robot(const std::string& robot, const std::string& base_dir);

}  // namespace gap::drivers
