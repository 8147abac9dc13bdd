#pragma once
/// @file keyboard_device.hpp
/// Keyboard teleoperation in a terminal (also over SSH): raw mode (no line buffering, no
/// echo; Ctrl-C still signals), restored on destruction. A terminal reports key presses
/// (with auto-repeat) but no releases, so a motion key stays active for `hold_s` after its
/// last press or repeat, and the keyboard's deadman is activity (teleop.deadman_timeout_s).
///
/// Keys: w/s +x/-x, a/d +y/-y, r/f +z/-z, z/x roll +/-, t/g pitch +/-, c/v yaw +/-
/// (a space of keys the robosuite keyboard uses too); space toggles the gripper, o opens,
/// p closes; b begins an episode, y stops it as a success, n as a failure, u discards it;
/// q quits. Other keys and escape sequences (arrows) are ignored and counted.

#include <termios.h>

#include <array>
#include <string>

#include "gap/common/config.hpp"
#include "gap/teleop/input_device.hpp"

namespace gap::teleop {

struct KeyboardConfig {
  std::string device;   ///< "" : the controlling terminal (stdin if it is one, else /dev/tty); or a tty / pty path
  double hold_s = 0.6;  ///< a motion key acts this long after its last press / repeat [s]
  void bind(gap::ConfigSchema& schema, const std::string& prefix);
};

/// The help text printed when the keyboard device starts.
const char* keyboard_help() noexcept;

class KeyboardDevice final : public InputDevice {
 public:
  /// @throws std::runtime_error if the device is not a terminal or cannot be opened.
  explicit KeyboardDevice(const KeyboardConfig& config);
  ~KeyboardDevice() override;  ///< restores the terminal
  KeyboardDevice(const KeyboardDevice&) = delete;
  KeyboardDevice& operator=(const KeyboardDevice&) = delete;

  void poll(int64_t now_us, OperatorCommand* cmd) noexcept override;
  bool finished() const noexcept override { return finished_; }
  const InputCounters& counters() const noexcept override { return counters_; }
  const char* kind() const noexcept override { return "keyboard"; }
  /// Restores the terminal now (idempotent; also what the destructor does).
  void restore() noexcept;

 private:
  void handle_key(unsigned char key, int64_t now_us, OperatorCommand* cmd) noexcept;

  KeyboardConfig config_;
  int fd_ = -1;
  bool own_fd_ = false;
  bool raw_ = false;
  bool finished_ = false;
  termios saved_{};
  std::array<double, 6> axis_value_{};      ///< vx vy vz wx wy wz
  std::array<int64_t, 6> axis_until_us_{};  ///< active until
  int escape_state_ = 0;                    ///< inside an escape sequence
  InputCounters counters_{};
};

}  // namespace gap::teleop
