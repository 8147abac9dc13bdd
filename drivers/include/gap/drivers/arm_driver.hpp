#pragma once
/// @file arm_driver.hpp
/// The bus-independent part of gap-driver-can and gap-driver-serial: the safety state
/// machine, command checking and clamping, fault latching, and the ARM_STATE /
/// DRIVER_STATUS messages. A Backend (backend.hpp: CanBackend, DynamixelBackend) does the
/// bus work.
///
/// States (driver_status_t.STATE_*):
/// - DISABLED: power stage off (CAN: not in motor mode; Dynamixel: torque off).
/// - ENABLING: safe start. (1) probe: power on with zero gains and read every actuator for
///   `probe_cycles` cycles; refuse (FAULT + FAULT_JOINT_LIMIT, power off) if a joint is
///   outside its limits, or (FAULT + FAULT_MISSING_REPLY) if one does not answer;
///   (2) ramp: hold the measured position while the gains ramp from 0 over `ramp_s`: no jump.
/// - ENABLED: follows fresh ARM_COMMANDs, clamped again to the robot description's limits
///   (the driver trusts no one); holds its position until the first command arrives.
/// - DAMPING: tau = -kd dq (+ g(q) with gravity compensation). Entered when commands expire
///   (FAULT_COMMAND_TIMEOUT), on ESTOP, and before every power-off ("safe stop": damping for
///   `stop_damping_s`, then off).
/// - FAULT: a latched fault (missing replies N times in a row, bus-off, transport failure,
///   an actuator's own error, a stalled joint, refusal to enable): damping, then power off.
/// Nothing leaves DAMPING or FAULT by itself: recovery is an explicit request_recover()
/// (gap-driver-* map ESTOP release, estop_t.engage = false, to it), which clears actuator
/// errors and re-enables from where the arm is: with nothing latched and the arm enabled it
/// changes nothing; while still powered (damping, an ESTOP's stop) the gains ramp up from
/// the ones last sent; only from DISABLED / FAULT does the safe start run again.
///
/// Gravity compensation (DriverSettings::gravity_compensation): every torque the driver
/// chooses itself (the probe once the positions are read and plausible, the ramp, the hold,
/// damping, MODE_POSITION / MODE_VELOCITY / MODE_DAMPING commands) carries g(q) of the
/// measured pose (gap::Dynamics on the robot description) as feed-forward, clamped to the
/// effort limit. MODE_TORQUE and MODE_IMPEDANCE commands carry their sender's own.
///
/// Real-time contract: after construction, cycle(), set_command() and the accessors allocate
/// nothing, log only through gap::rt_log, and throw nothing (tests/drivers/test_alloc.cpp).

#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/driver_status_t.hpp>

#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/dynamics.hpp"
#include "gap/common/kinematics.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/common/stats.hpp"
#include "gap/drivers/backend.hpp"

namespace gap::drivers {

/// driver_status_t.STATE_* values.
enum class DriverState : int8_t {
  kDisabled = 0,
  kEnabling = 1,
  kEnabled = 2,
  kDamping = 3,
  kFault = 4,
};
const char* to_string(DriverState s) noexcept;

/// Driver-defined motor_error code (beyond the actuators' own): the joint did not follow its
/// target for `stall_s` (a stuck actuator or a blocked joint).
inline constexpr int32_t kMotorErrorStall = 0x10000;

/// Per-joint settings of the safety layer (joint frame).
struct JointSettings {
  double direction = 1.0;      ///< +1 or -1: joint = direction * actuator + offset
  double offset = 0.0;         ///< [rad] joint angle at actuator zero
  double kp = 50.0;            ///< position-mode stiffness and the hold stiffness [N m/rad]
  double kd = 1.0;             ///< position-mode damping [N m s/rad]
  double damping_kd = 1.0;     ///< damping-hold gain [N m s/rad]
  double max_kp = 200.0;       ///< impedance commands are clamped to these gains
  double max_kd = 5.0;
  double lower = -1.0;         ///< [rad] position limits (robot description)
  double upper = 1.0;
  double velocity = 1.0;       ///< [rad/s] velocity limit
  double effort = 1.0;         ///< [N m] torque limit (min of description and actuator)
};

/// Settings of the safety layer.
struct DriverSettings {
  double rate_hz = 1000.0;            ///< bus cycle rate the caller runs cycle() at
  double command_expiry_s = 0.05;     ///< ARM_COMMAND older than this: damping hold
  int probe_cycles = 20;              ///< zero-gain reads before enabling
  int probe_timeout_cycles = 200;     ///< give up enabling (FAULT) after this many
  double ramp_s = 1.0;                ///< gain ramp on enable
  double stop_damping_s = 0.5;        ///< damping before power-off
  double max_position_error = 0.3;    ///< [rad] targets kept within this of the measured q
  double stall_s = 0.5;               ///< clamped by max_position_error this long: stall fault
  int missing_limit = 5;              ///< consecutive missing replies of one actuator: fault
  bool auto_enable = true;            ///< false: read limp (zero-gain probe) until request_enable / recovery
  std::vector<JointSettings> joints;  ///< one per robot joint (robot description order)
  bool has_gripper = false;           ///< the last actuator is a gripper
  double gripper_closed = 0.0;        ///< [rad] actuator position at opening 0
  double gripper_open = 1.0;          ///< [rad] actuator position at opening 1
  double gripper_kp = 5.0;
  double gripper_kd = 0.2;
  bool gravity_compensation = false;             ///< add g(q) (see above); needs inertias
  std::array<double, 3> gravity{0.0, 0.0, -9.81};  ///< [m/s^2] in the robot's base frame
  double payload_mass = 0.0;                     ///< [kg] carried at the tip
  std::array<double, 3> payload_com{0.0, 0.0, 0.0};  ///< [m] its centre of mass, tip frame
};

/// Fill `joints` limits from a robot description, keeping the rest of each JointSettings.
/// @throws std::invalid_argument if the sizes differ.
void apply_robot_limits(const RobotModel& model, DriverSettings* settings);

/// The safety state machine around one backend.
class ArmDriver {
 public:
  /// @throws std::invalid_argument if settings and backend disagree on sizes.
  ArmDriver(const RobotModel& model, DriverSettings settings, std::unique_ptr<Backend> backend);
  ~ArmDriver();
  ArmDriver(const ArmDriver&) = delete;
  ArmDriver& operator=(const ArmDriver&) = delete;

  /// Hand in a new ARM_COMMAND received at receive_us (driver clock). Wrong size, unknown
  /// mode, a mode the backend cannot carry out, or NaN/Inf: rejected (counted,
  /// FAULT_COMMAND_REJECTED), the previous one stays.
  void set_command(const arm_command_t& command, int64_t receive_us) noexcept;
  /// Run the safe start (from DISABLED), or leave the limp probe of auto_enable = false.
  void request_enable() noexcept;
  /// Explicit recovery (ESTOP release): clears latched faults and actuator errors and
  /// re-enables from where the arm is: no change when enabled with nothing latched; a ramp
  /// up from the gains last sent while still powered (DAMPING, an ESTOP's stop); the safe
  /// start from DISABLED / FAULT (after a fault's stop, once the power is off).
  /// The only way out of DAMPING (after command expiry) and FAULT.
  void request_recover() noexcept;
  /// ESTOP engaged: damping, then power off; stays off until request_recover().
  void set_estop(bool engaged) noexcept;
  /// Safe stop for shutdown: damping, then power off; stopped() becomes true.
  void request_stop() noexcept;

  /// One bus cycle at now_us: compute the commands, run the bus exchange, update the state.
  void cycle(int64_t now_us) noexcept;

  /// ARM_STATE of the last cycle (utime = that cycle's now_us; seq stamped by the publisher).
  const arm_state_t& state() const noexcept { return state_; }
  /// The same message, for the publisher to stamp its seq.
  arm_state_t& mutable_state() noexcept { return state_; }
  /// DRIVER_STATUS with counters and statistics up to now (resets the timing window).
  driver_status_t& status(int64_t now_us) noexcept;
  DriverState driver_state() const noexcept { return reported(phase_); }
  /// True after request_stop() once the power stage is off.
  bool stopped() const noexcept { return requests_.stop && !powered(); }
  /// Faults latched until request_recover() (arm_state_t.FAULT_* bits).
  int32_t latched_faults() const noexcept { return latched_; }
  /// Commands sent in the last cycle (actuator frame), for tests.
  const ActuatorCommand& last_command(int i) const noexcept { return cmd_[static_cast<size_t>(i)]; }
  /// Totals since start.
  int64_t cycles() const noexcept { return cycles_; }
  int64_t commands_clamped() const noexcept { return commands_clamped_; }
  int64_t commands_rejected() const noexcept { return commands_rejected_; }
  int64_t commands_expired() const noexcept { return commands_expired_; }
  /// Time the last cycle spent waiting for replies [us] (bench).
  double last_wait_us() const noexcept { return last_wait_us_; }
  /// Gravity feed-forward of the last cycle [N m] (joint frame; 0 when off).
  double gravity_torque(int i) const noexcept { return grav_[static_cast<size_t>(i)]; }
  bool gravity_compensation() const noexcept { return dyn_ != nullptr; }
  const Backend& backend() const noexcept { return *backend_; }
  Backend& backend() noexcept { return *backend_; }

 private:
  /// Where the safety state machine is: the one source of the reported DriverState
  /// (reported()), of whether the power stage is on (powered()) and of which commands are
  /// sent (build_commands()).
  enum class Phase : uint8_t {
    kDisabled,       ///< power stage off                                   DISABLED
    kProbe,          ///< safe start 1: zero gains, reading every actuator  ENABLING
    kRamp,           ///< safe start 2: hold, gains 0 -> kp / kd            ENABLING
    kRun,            ///< following fresh commands                          ENABLED
    kDamp,           ///< damping hold after command expiry (latched)       DAMPING
    kStopping,       ///< safe stop: damping for stop_damping_s, then off   DAMPING
    kFaultStopping,  ///< the same after a latched fault                    FAULT
    kFault,          ///< power stage off after a latched fault             FAULT
  };
  static DriverState reported(Phase p) noexcept;
  bool powered() const noexcept { return phase_ != Phase::kDisabled && phase_ != Phase::kFault; }
  bool stopping() const noexcept { return phase_ == Phase::kStopping || phase_ == Phase::kFaultStopping; }

  // Named transitions.
  void start_probe() noexcept;                ///< kDisabled -> kProbe (power on, zero gains)
  /// -> kRamp from the measured position, gains from the scale last sent (0 after a probe).
  void start_ramp(int64_t now_us) noexcept;
  void finish_probe(int64_t now_us) noexcept; ///< kProbe -> kRamp (engage), or a refusal
  void expire_commands() noexcept;            ///< kRun -> kDamp
  void begin_stop(Phase end) noexcept;        ///< -> kStopping / kFaultStopping, then `end`
  void finish_stop() noexcept;                ///< power off: kStopping -> stop_target_
  void enter_fault(int32_t flags) noexcept;   ///< latch flags -> kFaultStopping / kFault
  void recover(int64_t now_us) noexcept;      ///< request_recover(): clear, safe start again

  // The steps of cycle().
  void handle_requests(int64_t now_us) noexcept;
  void exchange() noexcept;
  void advance(int64_t now_us) noexcept;
  void step_probe(int64_t now_us) noexcept;
  void update_state() noexcept;
  void publish_state(int64_t now_us) noexcept;
  int32_t fault_flags() const noexcept;

  // The steps of build_commands().
  void build_commands(int64_t now_us) noexcept;
  void ramp_commands(int64_t now_us) noexcept;
  double ramp_gain(int64_t now_us) const noexcept;
  /// @return false if the phase changed (expiry, stall): build again for the new phase.
  bool run_commands(int64_t now_us) noexcept;
  void joint_command(size_t k, bool fresh, bool* clamped) noexcept;
  void check_stall(size_t k, bool far, const ActuatorCommand& c) noexcept;
  void gripper_command(bool fresh, bool* clamped) noexcept;
  void damping_commands() noexcept;
  /// g(q) of the last known pose into grav_ (zero if off or the pose is not trustworthy).
  void update_gravity() noexcept;
  bool pose_plausible() const noexcept;
  void to_actuator_frame() noexcept;
  bool command_fresh(int64_t now_us) const noexcept;
  void hold_here() noexcept;
  int64_t now_us_ = 0;

  DriverSettings s_;
  std::unique_ptr<Backend> backend_;
  Kinematics kin_;
  std::unique_ptr<Dynamics> dyn_;  // null: no gravity compensation
  std::array<double, kMaxActuators> grav_{};  // joint frame
  double sent_gain_ = 0.0;  // gain scale of the last commands: 0 limp / damping .. 1 full
  double ramp_from_ = 0.0;  // the ramp's starting scale
  int nj_ = 0;   // robot joints
  int na_ = 0;   // actuators
  // Latest accepted command (copied into fixed storage).
  struct Cmd {
    bool have = false;
    int8_t mode = 0;
    int64_t seq = -1;
    int64_t state_seq = -1;
    int64_t receive_us = 0;
    std::array<double, kMaxJoints> q{}, dq{}, tau{}, kp{}, kd{};
    double gripper = 0.0;
  } command_;
  bool last_command_rejected_ = false;
  int64_t command_seq_applied_ = -1;
  int64_t enabled_since_us_ = 0;

  Phase phase_ = Phase::kDisabled;
  /// Where a safe stop ends: kDisabled or kFault (set by the last begin_stop(): an ESTOP
  /// engaged during a fault's stop makes it end in kDisabled; the faults stay latched).
  Phase stop_target_ = Phase::kDisabled;
  /// What was asked from outside; handled by the next cycle (stop and estop stay set).
  struct Requests {
    bool enable = false;
    bool recover = false;
    bool stop = false;
    bool estop = false;
    bool probe_only = false;  ///< auto_enable = false: stay in the probe until asked
  } requests_;
  /// Progress of the zero-gain probe (kProbe).
  struct ProbeProgress {
    int cycles = 0;
    int incomplete = 0;     ///< consecutive probe cycles with a missing reply
    bool answered = false;  ///< every actuator answered at least once in this probe
  } probe_;
  int32_t latched_ = 0;
  int32_t cycle_flags_ = 0;
  int64_t phase_start_us_ = 0;

  std::array<ActuatorFeedback, kMaxActuators> fb_{};
  std::array<ActuatorCommand, kMaxActuators> cmd_{};
  std::array<double, kMaxActuators> hold_q_{};        // joint frame
  std::array<double, kMaxActuators> q_{}, dq_{}, tau_{};  // joint frame, last known
  std::array<bool, kMaxActuators> known_{};
  std::array<bool, kMaxActuators> seen_{};  // answered since the last power-on
  std::array<int32_t, kMaxActuators> missing_{};
  std::array<int32_t, kMaxActuators> motor_error_{};
  std::array<int32_t, kMaxActuators> stall_cycles_{};
  std::array<double, kMaxActuators> temperature_{};

  arm_state_t state_{};
  driver_status_t status_{};
  DurationStats cycle_stats_;
  int64_t window_start_us_ = 0;
  int64_t window_cycles_ = 0;
  int64_t cycles_ = 0;
  BusTotals bus_;
  int64_t missing_total_ = 0;
  int64_t commands_clamped_ = 0, commands_rejected_ = 0, commands_expired_ = 0;
  double last_wait_us_ = 0.0;
};

}  // namespace gap::drivers
