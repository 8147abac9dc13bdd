#pragma once
/// @file mit_bus_emulator.hpp
/// An MIT-mode actuator bus for tests, benchmarks and bring-up by hand (gap-emu-can): it
/// answers `struct can_frame`s on a SOCK_SEQPACKET descriptor the way CubeMars / Damiao
/// actuators do (enter / exit / zero / clear-error frames, command frames with a reply per
/// frame), runs simple joint dynamics per command (I ddq = tau - b dq - g(q), tau from the MIT
/// law, clamped to the model's torque range; one fixed step dt per command, so runs are
/// deterministic), and injects faults on request: dropped and corrupted replies, error
/// frames, bus-off, a stuck actuator, an actuator error code.
/// Gravity (set_gravity): the first N actuators are the joints of a robot description
/// (actuator frame = joint frame) and feel its gravity torques g(q) (gap::Dynamics), also
/// while switched off, so a limp arm falls until it rests on its joint stops (`lower` /
/// `upper`), unless brakes hold the actuators that are out of motor mode.
/// Thread-safe: serve() in one thread, fault calls from another.

#include <linux/can.h>

#include <atomic>
#include <memory>
#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

#include "gap/common/dynamics.hpp"
#include "gap/drivers/mit_protocol.hpp"

namespace gap::drivers::emu {

struct EmuActuator {
  uint32_t can_id = 1;
  uint32_t master_id = 0;       ///< replies go out on this id
  mit::ActuatorModel model{};
  double q0 = 0.0;              ///< [rad] starting position
  double inertia = 0.02;        ///< [kg m^2]
  double friction = 0.05;       ///< [N m s/rad] viscous
  double lower = -1e9;          ///< [rad] hard stops: the joint rests there (dq = 0)
  double upper = 1e9;
};

/// What the emulator saw of one actuator (for tests).
struct EmuActuatorView {
  double q = 0.0, dq = 0.0, tau = 0.0;
  bool enabled = false;
  int64_t commands = 0;             ///< command frames received
  mit::Command last{};              ///< last command frame, decoded
  double max_abs_p_cmd_enabled = 0; ///< largest |p*| with kp > 0 seen while enabled
  double max_abs_tau_ff = 0;        ///< largest |tau_ff| seen
  double max_jump_on_enable = 0;    ///< largest |p* - q| with kp > 0 in the first 50 commands after enter
  double gravity = 0;               ///< [N m] g(q) this actuator felt in its last step
  int enters = 0, exits = 0, zeros = 0, clears = 0;
};

class MitBusEmulator {
 public:
  /// @param dt_s integration step per command frame.
  explicit MitBusEmulator(std::vector<EmuActuator> actuators, double dt_s = 0.001);
  ~MitBusEmulator();

  /// Serve frames arriving on `fd` (one end of a socketpair or an accepted connection);
  /// takes ownership. Replaces any previous descriptor.
  void attach(int fd);
  /// Handle frames for up to timeout_us. @return frames handled, -1 if the peer closed.
  int poll(int64_t timeout_us);
  /// poll() until stop() (for a std::thread).
  void serve();
  void stop() noexcept { stop_.store(true); }

  // Fault injection (index = actuator position in the constructor's list).
  /// Drop the next n replies of actuator i (n < 0: all until called again with 0).
  void drop_replies(int i, int n);
  /// Corrupt the next n replies of actuator i (first data byte scrambled: matches nobody).
  void corrupt_replies(int i, int n);
  /// Send one error frame (controller problem) before the next reply.
  void send_error_frame();
  /// Bus-off: one bus-off error frame, then silence until clear_bus_off().
  void bus_off();
  void clear_bus_off();
  /// A stuck actuator: position and velocity freeze (it still answers).
  void set_stuck(int i, bool stuck);
  /// The actuator reports `code` in its replies (0 = clear).
  void set_motor_error(int i, int code);
  /// Teleport actuator i (set-up of a test: "the arm starts away from zero").
  void set_position(int i, double q);
  /// The first dyn.num_joints() actuators feel the gravity of `dyn` (see above).
  void set_gravity(const gap::Dynamics& dyn);
  /// Brakes hold every actuator that is out of motor mode (released on enter).
  void set_brakes(bool on);
  /// Let the arm move for `seconds` with no command frames (a limp arm between cycles).
  void advance(double seconds);

  EmuActuatorView view(int i) const;
  int size() const noexcept { return static_cast<int>(act_.size()); }

 private:
  struct State {
    EmuActuator spec;
    EmuActuatorView v;
    int drop = 0;
    int corrupt = 0;
    bool stuck = false;
    int error = 0;
    int since_enter = 0;
  };
  void handle(const can_frame& f);
  void reply(State& s);
  void step(State& s, const mit::Command& c);
  double gravity_on(const State& s) const;

  mutable std::mutex mutex_;
  std::vector<State> act_;
  double dt_;
  int fd_ = -1;
  bool pending_error_frame_ = false;
  bool pending_bus_off_ = false;
  bool bus_off_ = false;
  std::unique_ptr<gap::Dynamics> dyn_;
  bool brakes_ = false;
  std::atomic<bool> stop_{false};
};

/// Listen on a SOCK_SEQPACKET Unix socket path (removing a stale one). @return the fd.
/// @throws std::runtime_error
int listen_seqpacket(const std::string& path);

}  // namespace gap::drivers::emu
