#include "gap/drivers/driver_config.hpp"

#include <cmath>

#include "gap/common/dynamics.hpp"

#include "gap/drivers/can_backend.hpp"
#include "gap/drivers/dynamixel_backend.hpp"
#include "gap/drivers/mit_protocol.hpp"

namespace gap::drivers {

namespace {

void bind_safety(ConfigSchema& s, SafetyConfig* c) {
  s.add("safety.rate_hz", &c->rate_hz, 1.0, 5000.0, "bus cycle rate [Hz]: the driver owns the clock");
  s.add("safety.command_expiry_ms", &c->command_expiry_ms, 1.0, 10000.0,
        "ARM_COMMAND older than this: damping hold (latched until recovery) [ms]");
  s.add("safety.probe_cycles", &c->probe_cycles, 1, 100000, "zero-gain reads before enabling");
  s.add("safety.probe_timeout_s", &c->probe_timeout_s, 0.01, 60.0,
        "give up enabling (fault) if not every actuator answered by then [s]");
  s.add("safety.ramp_s", &c->ramp_s, 0.0, 30.0, "gain ramp on enable [s]");
  s.add("safety.stop_damping_s", &c->stop_damping_s, 0.0, 30.0, "damping before power-off [s]");
  s.add("safety.max_position_error", &c->max_position_error, 0.001, 3.2,
        "position targets are kept within this of the measured position [rad]");
  s.add("safety.stall_s", &c->stall_s, 0.001, 60.0,
        "a joint that stays max_position_error behind its target this long is a stall fault [s]");
  s.add("safety.missing_limit", &c->missing_limit, 1, 100000,
        "consecutive missing replies of one actuator that make a fault");
  s.add("safety.auto_enable", &c->auto_enable,
        "enable after the safe start; false: stay limp, reading positions with zero gains, until ESTOP release");
  s.add("safety.status_hz", &c->status_hz, 0.1, 1000.0, "DRIVER_STATUS rate [Hz]");
}

void bind_gravity(ConfigSchema& s, GravityConfig* c) {
  s.add("gravity.compensation", &c->compensation, {"auto", "on", "off"},
        "add the gravity torques g(q) of the measured pose to hold, damping and position commands: "
        "auto = on when the robot description has inertias (and the actuators take torques)");
  s.add("gravity.vector", &c->vector, 3, 3, -100.0, 100.0, "gravitational acceleration in the base frame [m/s^2]");
  s.add("gravity.payload_mass", &c->payload_mass, 0.0, 100.0, "mass carried at the tip, not in the URDF [kg]");
  s.add("gravity.payload_com", &c->payload_com, 3, 3, -2.0, 2.0, "its centre of mass in the tip frame [m]");
}

/// Fill the gravity settings: `torques` says whether the actuators take a feed-forward torque.
void apply_gravity(const GravityConfig& g, const RobotModel& model, bool torques, const std::string& why_not,
                   const std::string& source, DriverSettings* s) {
  const bool inertia = Dynamics(model).has_inertia();
  if (g.compensation == "on" && !inertia)
    throw ConfigError(source, "gravity.compensation",
                      "\"on\", but robot description '" + model.name() + "' has no <inertial> masses");
  if (g.compensation == "on" && !torques) throw ConfigError(source, "gravity.compensation", "\"on\", but " + why_not);
  s->gravity_compensation = g.compensation == "on" || (g.compensation == "auto" && inertia && torques);
  for (size_t i = 0; i < 3; ++i) {
    s->gravity[i] = g.vector[i];
    s->payload_com[i] = g.payload_com[i];
  }
  s->payload_mass = g.payload_mass;
}

void bind_realtime(ConfigSchema& s, RealtimeConfig* c) {
  s.add("realtime.enable", &c->enable, "SCHED_FIFO + mlockall for the cycle thread");
  s.add("realtime.priority", &c->priority, 1, 99, "SCHED_FIFO priority");
  s.add("realtime.cpu", &c->cpu, -1, 1023, "pin to this CPU (-1: no pinning)");
}

void bind_joints(ConfigSchema& s, JointArrays* j) {
  s.add("joints.direction", &j->direction, 0, kMaxJoints, -1.0, 1.0,
        "+1 or -1 per joint: joint = direction * actuator + zero_offset (empty: all +1)");
  s.add("joints.zero_offset", &j->zero_offset, 0, kMaxJoints, -12.6, 12.6,
        "joint angle at actuator zero [rad] (empty: all 0)");
  s.add("joints.kp", &j->kp, 0, kMaxJoints, 0.0, 5000.0, "position-mode and hold stiffness [N m/rad]");
  s.add("joints.kd", &j->kd, 0, kMaxJoints, 0.0, 500.0, "position-mode and hold damping [N m s/rad]");
  s.add("joints.damping_kd", &j->damping_kd, 0, kMaxJoints, 0.0, 500.0, "damping-hold gain [N m s/rad]");
  s.add("joints.max_kp", &j->max_kp, 0, kMaxJoints, 0.0, 5000.0, "impedance kp clamp [N m/rad]");
  s.add("joints.max_kd", &j->max_kd, 0, kMaxJoints, 0.0, 500.0, "impedance kd clamp [N m s/rad]");
}

/// Per-joint value i of an optional array, or the default when the array is empty.
double at_or(const std::vector<double>& v, size_t i, double def) { return v.empty() ? def : v[i]; }

void check_size(const std::vector<double>& v, size_t n, bool optional, const std::string& key,
                const std::string& source) {
  if ((optional && v.empty()) || v.size() == n) return;
  throw ConfigError(source, key, "has " + std::to_string(v.size()) + " entries, the robot has " +
                                     std::to_string(n) + " joints");
}

DriverSettings make_settings(const SafetyConfig& sc, const JointArrays& j, const RobotModel& model,
                             const std::string& source) {
  const auto n = static_cast<size_t>(model.num_joints());
  check_size(j.direction, n, true, "joints.direction", source);
  check_size(j.zero_offset, n, true, "joints.zero_offset", source);
  check_size(j.kp, n, true, "joints.kp", source);
  check_size(j.kd, n, true, "joints.kd", source);
  check_size(j.damping_kd, n, true, "joints.damping_kd", source);
  check_size(j.max_kp, n, true, "joints.max_kp", source);
  check_size(j.max_kd, n, true, "joints.max_kd", source);
  for (double d : j.direction)
    if (d != 1.0 && d != -1.0) throw ConfigError(source, "joints.direction", "entries must be +1 or -1");
  DriverSettings s;
  s.rate_hz = sc.rate_hz;
  s.command_expiry_s = sc.command_expiry_ms * 1e-3;
  s.probe_cycles = sc.probe_cycles;
  s.probe_timeout_cycles = std::max(sc.probe_cycles + 1, static_cast<int>(std::ceil(sc.probe_timeout_s * sc.rate_hz)));
  s.ramp_s = sc.ramp_s;
  s.stop_damping_s = sc.stop_damping_s;
  s.max_position_error = sc.max_position_error;
  s.stall_s = sc.stall_s;
  s.missing_limit = sc.missing_limit;
  s.auto_enable = sc.auto_enable;
  s.joints.resize(n);
  for (size_t i = 0; i < n; ++i) {
    JointSettings& js = s.joints[i];
    js.direction = at_or(j.direction, i, 1.0);
    js.offset = at_or(j.zero_offset, i, 0.0);
    js.kp = at_or(j.kp, i, 30.0);
    js.kd = at_or(j.kd, i, 1.0);
    js.damping_kd = at_or(j.damping_kd, i, 1.0);
    js.max_kp = at_or(j.max_kp, i, 200.0);
    js.max_kd = at_or(j.max_kd, i, 5.0);
    js.effort = 0.0;  // robot description
  }
  apply_robot_limits(model, &s);
  return s;
}

int as_id(double v, int max, const std::string& key, const std::string& source) {
  if (v != std::floor(v) || v < 0 || v > max)
    throw ConfigError(source, key, "ids must be integers in [0, " + std::to_string(max) + "]");
  return static_cast<int>(v);
}

}  // namespace

RobotModel load_robot(const std::string& robot, const std::string& base_dir) {
  return RobotModel::load(robot.empty() ? default_robot_path() : resolve_path(base_dir, robot));
}

void bind_can_config(ConfigSchema& s, CanDriverConfig* c) {
  s.add("bus.transport", &c->transport, {},
        "can:IFACE (SocketCAN) or unix:PATH (emulator socket); several buses comma-separated (joints.bus picks)");
  s.add("bus.reply_timeout_us", &c->reply_timeout_us, 50, 100000,
        "wait this long for the replies of one cycle [us]");
  s.add("robot.description", &c->robot, {}, "robot.toml (\"\": the default robot, $GAP_ROBOT)");
  bind_safety(s, &c->safety);
  bind_gravity(s, &c->gravity);
  bind_realtime(s, &c->realtime);
  bind_joints(s, &c->joints);
  s.add("joints.can_id", &c->can_id, 1, kMaxJoints, 1.0, 2047.0, "CAN id per joint (robot order)");
  s.add("joints.master_id", &c->master_id, 0, kMaxJoints, 0.0, 2047.0,
        "the id each actuator replies on (CubeMars: usually 0; Damiao: its master id) (empty: 0)");
  s.add("joints.bus", &c->bus, 0, kMaxJoints, 0.0, 7.0,
        "bus of each joint: index into bus.transport's comma-separated list (empty: all on bus 0)");
  s.add("joints.model", &c->model,
        "actuator model: one name for all joints or one per joint (AK10-9, AK60-6, AK70-10, AK80-6, "
        "AK80-9, AK80-64, DM-J4310, DM-J4340, DM-J8009, custom)");
  s.add("custom.p_max", &c->custom_p_max, 0.1, 1000.0, "model \"custom\": position range +- [rad]");
  s.add("custom.v_max", &c->custom_v_max, 0.1, 1000.0, "model \"custom\": velocity range +- [rad/s]");
  s.add("custom.t_max", &c->custom_t_max, 0.1, 10000.0, "model \"custom\": torque range +- [N m]");
  s.add("custom.kp_max", &c->custom_kp_max, 0.1, 10000.0, "model \"custom\": kp range [0, max]");
  s.add("custom.kd_max", &c->custom_kd_max, 0.01, 1000.0, "model \"custom\": kd range [0, max]");
  s.add("custom.layout", &c->custom_layout, {"cubemars", "damiao"}, "model \"custom\": reply layout");
  s.add("gripper.enabled", &c->gripper, "an MIT actuator drives the gripper");
  s.add("gripper.can_id", &c->gripper_can_id, 1, 2047, "gripper CAN id");
  s.add("gripper.master_id", &c->gripper_master_id, 0, 2047, "gripper reply id");
  s.add("gripper.bus", &c->gripper_bus, 0, 7, "gripper bus index");
  s.add("gripper.model", &c->gripper_model, {}, "gripper actuator model");
  s.add("gripper.closed", &c->gripper_closed, -12.5, 12.5, "actuator position at opening 0 [rad]");
  s.add("gripper.open", &c->gripper_open, -12.5, 12.5, "actuator position at opening 1 [rad]");
  s.add("gripper.kp", &c->gripper_kp, 0.0, 500.0, "gripper stiffness [N m/rad]");
  s.add("gripper.kd", &c->gripper_kd, 0.0, 5.0, "gripper damping [N m s/rad]");
}

void bind_serial_config(ConfigSchema& s, SerialDriverConfig* c) {
  s.add("bus.port", &c->port, {}, "serial device (/dev/ttyUSB0, /dev/serial/by-id/...) or pty path");
  s.add("bus.baud", &c->baud, 9600, 4000000, "bit/s; must match the servos' Baud Rate register");
  s.add("bus.rs485", &c->rs485, "kernel RS-485 direction control (RTS); false for U2D2 / FTDI adapters");
  s.add("bus.reply_timeout_us", &c->reply_timeout_us, 100, 1000000, "sync read deadline [us]");
  s.add("bus.retry_timeout_us", &c->retry_timeout_us, 100, 1000000, "single re-read deadline [us]");
  s.add("bus.retries", &c->retries, 0, 10, "re-reads per servo and cycle after a timeout / CRC error");
  s.add("robot.description", &c->robot, {}, "robot.toml (\"\": the default robot, $GAP_ROBOT)");
  s.add("servo.control", &c->control, {"position", "current"},
        "position: goal position (servo PID); current: the driver's MIT law -> goal current");
  s.add("servo.configure", &c->configure_servos, "write operating modes and the gripper current limit at start");
  s.add("servo.position_gains", &c->position_gains, 3, 3, 0.0, 16383.0,
        "position control: Position P, I, D Gain registers of the joints, written before torque-on");
  s.add("servo.damping_gains", &c->damping_gains, 2, 2, 0.0, 16383.0,
        "position control: Position P and D Gain while damping (I = 0); P = 0: no pull-back, braked motion");
  bind_safety(s, &c->safety);
  bind_gravity(s, &c->gravity);
  bind_realtime(s, &c->realtime);
  bind_joints(s, &c->joints);
  s.add("joints.id", &c->id, 1, kMaxJoints, 0.0, 252.0, "Dynamixel id per joint (robot order)");
  s.add("joints.torque_constant", &c->torque_constant, 0, kMaxJoints, 0.01, 100.0,
        "[N m/A] current -> torque (empty: 1.5 each)");
  s.add("joints.current_limit", &c->current_limit, 0, kMaxJoints, 0.01, 20.0,
        "[A] goal current clamp in current control (empty: 2.0 each)");
  s.add("gripper.enabled", &c->gripper, "a servo drives the gripper (current-based position)");
  s.add("gripper.id", &c->gripper_id, 0, 252, "gripper servo id");
  s.add("gripper.closed", &c->gripper_closed, -3.14, 3.14, "servo angle at opening 0 [rad]");
  s.add("gripper.open", &c->gripper_open, -3.14, 3.14, "servo angle at opening 1 [rad]");
  s.add("gripper.current_limit", &c->gripper_current_limit, 0.01, 10.0, "gripper squeeze current [A]");
}

std::unique_ptr<ArmDriver> make_can_driver(const CanDriverConfig& c, const RobotModel& model,
                                           const std::string& source, std::unique_ptr<CanTransport> transport) {
  std::vector<std::unique_ptr<CanTransport>> v;
  v.push_back(std::move(transport));
  return make_can_driver(c, model, source, std::move(v));
}

namespace {

/// bus.transport "can:can0,can:can1" -> one spec per bus.
std::vector<std::string> split_transports(const std::string& transport, const std::string& source) {
  std::vector<std::string> specs;
  size_t start = 0;
  while (start <= transport.size()) {
    const size_t comma = transport.find(',', start);
    const std::string part = transport.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (part.empty()) throw ConfigError(source, "bus.transport", "empty transport in \"" + transport + "\"");
    specs.push_back(part);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return specs;
}

/// An actuator model by name: the table's, or "custom" from the custom.* keys.
mit::ActuatorModel can_model(const CanDriverConfig& c, const std::string& name, const std::string& key,
                             const std::string& source) {
  if (name == "custom") {
    mit::ActuatorModel custom;
    custom.p_max = c.custom_p_max;
    custom.v_max = c.custom_v_max;
    custom.t_max = c.custom_t_max;
    custom.kp_max = c.custom_kp_max;
    custom.kd_max = c.custom_kd_max;
    custom.layout = c.custom_layout == "damiao" ? mit::ReplyLayout::kDamiao : mit::ReplyLayout::kCubeMars;
    return custom;
  }
  const mit::ActuatorModel* m = mit::find_model(name);
  if (m == nullptr)
    throw ConfigError(source, key, "unknown model \"" + name + "\" (known: " + mit::model_names() + ", custom)");
  return *m;
}

}  // namespace

std::unique_ptr<ArmDriver> make_can_driver(const CanDriverConfig& c, const RobotModel& model,
                                           const std::string& source,
                                           std::vector<std::unique_ptr<CanTransport>> transports) {
  const std::vector<std::string> specs = split_transports(c.transport, source);
  const size_t buses = transports.empty() ? specs.size() : transports.size();
  DriverSettings s = make_settings(c.safety, c.joints, model, source);
  apply_gravity(c.gravity, model, true, "", source, &s);
  const auto n = static_cast<size_t>(model.num_joints());
  check_size(c.can_id, n, false, "joints.can_id", source);
  check_size(c.master_id, n, true, "joints.master_id", source);
  check_size(c.bus, n, true, "joints.bus", source);
  if (c.model.size() != 1 && c.model.size() != n)
    throw ConfigError(source, "joints.model", "give one model for all joints or one per joint");
  auto lookup = [&](const std::string& name, const std::string& key) { return can_model(c, name, key, source); };
  CanBackendConfig bc;
  bc.reply_timeout_us = c.reply_timeout_us;
  for (size_t i = 0; i < n; ++i) {
    CanActuator a;
    a.can_id = static_cast<uint32_t>(as_id(c.can_id[i], 2047, "joints.can_id", source));
    a.master_id = static_cast<uint32_t>(c.master_id.empty() ? 0 : as_id(c.master_id[i], 2047, "joints.master_id", source));
    a.model = lookup(c.model.size() == 1 ? c.model[0] : c.model[i], "joints.model");
    a.bus = c.bus.empty() ? 0 : as_id(c.bus[i], 7, "joints.bus", source);
    if (static_cast<size_t>(a.bus) >= buses)
      throw ConfigError(source, "joints.bus", "joint " + std::to_string(i) + " on bus " + std::to_string(a.bus) +
                                                  ", but bus.transport names " + std::to_string(buses));
    // The actuator cannot apply more than its range: the lower of both limits wins.
    s.joints[i].effort = std::min(s.joints[i].effort, a.model.t_max);
    s.joints[i].velocity = std::min(s.joints[i].velocity, a.model.v_max);
    s.joints[i].max_kp = std::min(s.joints[i].max_kp, a.model.kp_max);
    s.joints[i].max_kd = std::min(s.joints[i].max_kd, a.model.kd_max);
    const double reach = a.model.p_max - std::fabs(s.joints[i].offset);
    if (std::max(std::fabs(s.joints[i].lower), std::fabs(s.joints[i].upper)) > reach)
      throw ConfigError(source, "joints.zero_offset",
                        "joint " + std::to_string(i) + ": its limits do not fit the actuator's position range +-" +
                            std::to_string(a.model.p_max) + " rad");
    bc.actuators.push_back(a);
  }
  if (c.gripper) {
    CanActuator g;
    g.can_id = static_cast<uint32_t>(c.gripper_can_id);
    g.master_id = static_cast<uint32_t>(c.gripper_master_id);
    g.model = lookup(c.gripper_model, "gripper.model");
    g.bus = c.gripper_bus;
    if (static_cast<size_t>(g.bus) >= buses)
      throw ConfigError(source, "gripper.bus", "bus " + std::to_string(g.bus) + ", but bus.transport names " +
                                                   std::to_string(buses));
    bc.actuators.push_back(g);
    s.has_gripper = true;
    s.gripper_closed = c.gripper_closed;
    s.gripper_open = c.gripper_open;
    s.gripper_kp = c.gripper_kp;
    s.gripper_kd = c.gripper_kd;
  }
  for (size_t i = 0; i < bc.actuators.size(); ++i)
    for (size_t k = i + 1; k < bc.actuators.size(); ++k)
      if (bc.actuators[i].can_id == bc.actuators[k].can_id && bc.actuators[i].bus == bc.actuators[k].bus)
        throw ConfigError(source, "joints.can_id", "CAN id " + std::to_string(bc.actuators[i].can_id) + " used twice on one bus");
  if (transports.empty())
    for (const auto& spec : specs) transports.push_back(CanTransport::open(spec));
  auto backend = std::make_unique<CanBackend>(std::move(transports), std::move(bc));
  return std::make_unique<ArmDriver>(model, std::move(s), std::move(backend));
}

std::unique_ptr<ArmDriver> make_serial_driver(const SerialDriverConfig& c, const RobotModel& model,
                                              const std::string& source) {
  DriverSettings s = make_settings(c.safety, c.joints, model, source);
  const auto n = static_cast<size_t>(model.num_joints());
  check_size(c.id, n, false, "joints.id", source);
  check_size(c.torque_constant, n, true, "joints.torque_constant", source);
  check_size(c.current_limit, n, true, "joints.current_limit", source);
  // Position control runs the servo's own loop: there is no torque to add a feed-forward to.
  apply_gravity(c.gravity, model, c.control == "current",
                "servo.control = \"position\" takes no torques (use \"current\")", source, &s);
  DynamixelBackendConfig bc;
  bc.control = c.control == "current" ? DxlControl::kCurrent : DxlControl::kPosition;
  bc.configure = c.configure_servos;
  bc.reply_timeout_us = c.reply_timeout_us;
  bc.retry_timeout_us = c.retry_timeout_us;
  bc.retries = c.retries;
  auto reg = [](double v) { return static_cast<uint16_t>(std::lround(v)); };
  bc.position_gains = {reg(c.position_gains[0]), reg(c.position_gains[1]), reg(c.position_gains[2])};
  bc.damping_gains = {reg(c.damping_gains[0]), 0, reg(c.damping_gains[1])};
  for (size_t i = 0; i < n; ++i) {
    DxlServo sv;
    sv.id = static_cast<uint8_t>(as_id(c.id[i], 252, "joints.id", source));
    sv.torque_constant = at_or(c.torque_constant, i, 1.5);
    sv.current_limit = at_or(c.current_limit, i, 2.0);
    s.joints[i].effort = std::min(s.joints[i].effort, sv.torque_constant * sv.current_limit);
    // Position mode covers one turn around the servo's centre.
    const double reach = 3.14159265358979 - std::fabs(s.joints[i].offset);
    if (bc.control == DxlControl::kPosition &&
        std::max(std::fabs(s.joints[i].lower), std::fabs(s.joints[i].upper)) > reach + 1e-9) {
      // Narrow to what a one-turn servo can reach instead of refusing the description.
      s.joints[i].lower = std::max(s.joints[i].lower, -reach);
      s.joints[i].upper = std::min(s.joints[i].upper, reach);
    }
    bc.servos.push_back(sv);
  }
  if (c.gripper) {
    DxlServo g;
    g.id = static_cast<uint8_t>(c.gripper_id);
    g.current_limit = c.gripper_current_limit;
    bc.servos.push_back(g);
    bc.has_gripper = true;
    s.has_gripper = true;
    s.gripper_closed = c.gripper_closed;
    s.gripper_open = c.gripper_open;
    s.gripper_kp = 1.0;  // unused in servo position control; nonzero marks "holding"
    s.gripper_kd = 0.0;
  }
  for (size_t i = 0; i < bc.servos.size(); ++i)
    for (size_t k = i + 1; k < bc.servos.size(); ++k)
      if (bc.servos[i].id == bc.servos[k].id)
        throw ConfigError(source, "joints.id", "id " + std::to_string(bc.servos[i].id) + " used twice");
  SerialOptions so;
  so.baud = c.baud;
  so.rs485 = c.rs485;
  auto port = std::make_unique<SerialPort>(c.port, so);
  auto backend = std::make_unique<DynamixelBackend>(std::move(port), std::move(bc));
  return std::make_unique<ArmDriver>(model, std::move(s), std::move(backend));
}

}  // namespace gap::drivers
