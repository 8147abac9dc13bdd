#pragma once
/// @file evdev_device.hpp
/// Linux evdev input (gamepads, SpaceMouse): `struct input_event` records read from
/// /dev/input/eventN, from a pty / FIFO (live), or from a recorded file (replayed at the
/// pace of the records' own timestamps). No libevdev: the records are read directly, so
/// recorded streams work the same as devices.

#include <linux/input.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/teleop/input_device.hpp"

namespace gap::teleop {

/// Device path and the mapping of codes to the operator command. Codes are written as
/// kernel names ("ABS_Y", "REL_RZ", "BTN_TL", "KEY_SPACE"), as "TYPE:NUMBER" ("ABS:3",
/// "KEY:304"), or "" (unmapped); a leading '-' inverts an axis.
struct EvdevConfig {
  std::string device;          ///< /dev/input/event*, /dev/input/by-id/..., a pty / FIFO, or a recorded file
  std::string mode = "auto";   ///< auto (*.txt: script, other regular file: replay, else live) | live | replay | script
  bool grab = true;            ///< EVIOCGRAB: the desktop does not also act on the device
  double reopen_s = 1.0;       ///< retry period after the device is lost [s]
  std::vector<double> abs_range = {-32768.0, 32767.0};  ///< ABS range where the device cannot be asked (files, ptys; hats are -1..1)
  double deadzone = 0.1;       ///< fraction of an axis' half range read as 0
  double rel_full_scale = 350; ///< REL value read as full deflection (SpaceMouse ~350)
  double rel_timeout_s = 0.1;  ///< a REL axis silent this long is back at rest (evdev drops zero REL values)
  double long_press_s = 1.0;   ///< episode_toggle held this long: discard instead
  // Axes of the command: linear x y z, angular x y z, gripper (positive opens).
  std::string vx = "-ABS_Y", vy = "-ABS_X", vz = "-ABS_RY";
  std::string wx = "ABS_HAT0Y", wy = "ABS_HAT0X", wz = "-ABS_RX";
  std::string gripper_axis;
  // Buttons.
  std::string deadman = "BTN_TL";
  std::string gripper_open, gripper_close, gripper_toggle = "BTN_SOUTH";
  std::string episode_start = "BTN_START", episode_success = "BTN_NORTH", episode_failure = "BTN_WEST",
              episode_discard = "BTN_SELECT", episode_toggle;
  std::string quit;

  /// Binds every key under `prefix` (e.g. "teleop.evdev.").
  void bind(gap::ConfigSchema& schema, const std::string& prefix);
  /// Checks the mapping (codes known, axes ABS / REL, buttons KEY, abs_range ordered).
  /// @throws ConfigError naming `source` (the config file) and the key.
  void validate(const std::string& source) const;
};

/// A parsed code: type (EV_ABS, EV_REL, EV_KEY) and code; `invert` for axes.
struct EventCode {
  uint16_t type = 0;
  uint16_t code = 0;
  bool invert = false;
  bool valid = false;
};

/// Parses a code name (see EvdevConfig). @throws ConfigError naming `source` and `key` if unknown.
EventCode parse_event_code(const std::string& text, const std::string& key, const std::string& source = "teleop.evdev");

/// Writes `events` as a stream of `struct input_event` (the format read here, the kernel's):
/// how tests and scripts make recorded input. @return false if the file cannot be written.
bool write_input_events(const std::string& path, const std::vector<input_event>& events);
/// One record at time t [s].
input_event make_input_event(double t_s, uint16_t type, uint16_t code, int32_t value);
/// Parses a text script, one event a line: `TIME_S CODE VALUE` ("0.3 BTN_TL 1",
/// "0.4 ABS_Y -32767"; '#' starts a comment), each followed by a SYN_REPORT; the type comes
/// from the code's name. Time 0 is the script's start (a SYN_REPORT at 0 comes first).
/// @throws ConfigError naming `source` and the line.
std::vector<input_event> parse_input_script(const std::string& text, const std::string& source);

class EvdevDevice final : public InputDevice {
 public:
  /// Opens the device (or loads the recorded file). @throws ConfigError for a bad mapping,
  /// std::runtime_error if the device cannot be opened.
  explicit EvdevDevice(const EvdevConfig& config);
  ~EvdevDevice() override;
  EvdevDevice(const EvdevDevice&) = delete;
  EvdevDevice& operator=(const EvdevDevice&) = delete;

  void poll(int64_t now_us, OperatorCommand* cmd) noexcept override;
  bool finished() const noexcept override { return finished_; }
  const InputCounters& counters() const noexcept override { return counters_; }
  const char* kind() const noexcept override { return replay_ ? "evdev-replay" : "evdev"; }
  const std::string& device_name() const noexcept { return name_; }

 private:
  enum Axis { kVx, kVy, kVz, kWx, kWy, kWz, kGripper, kNumAxes };
  enum Button {
    kDeadman, kGripperOpen, kGripperClose, kGripperToggle, kEpisodeStart, kEpisodeSuccess,
    kEpisodeFailure, kEpisodeDiscard, kEpisodeToggle, kQuit, kNumButtons
  };
  void open_live();
  void close_fd() noexcept;
  void read_live(int64_t now_us, OperatorCommand* cmd) noexcept;
  void handle(const input_event& ev, int64_t now_us, OperatorCommand* cmd) noexcept;
  void apply_axes(OperatorCommand* cmd) const noexcept;
  double normalize_abs(uint16_t code, int32_t value) const noexcept;

  EvdevConfig config_;
  std::array<EventCode, kNumAxes> axes_{};
  std::array<EventCode, kNumButtons> buttons_{};
  std::array<double, kNumAxes> axis_value_{};      ///< normalized, signed as mapped
  std::array<int64_t, kNumAxes> axis_rel_us_{};    ///< last REL event per axis (rest after a timeout)
  std::array<bool, kNumButtons> held_{};
  int64_t toggle_pressed_us_ = 0;
  std::array<std::array<int32_t, 2>, ABS_CNT> abs_range_{};  ///< per ABS code: min, max
  int fd_ = -1;
  bool replay_ = false;
  bool finished_ = false;
  bool lost_ = false;
  int64_t retry_us_ = 0;
  std::string name_;
  // Live reading: records may arrive split (pipes, ptys); the remainder waits here.
  std::array<uint8_t, 64 * sizeof(input_event)> buffer_{};
  size_t buffered_ = 0;
  // Replay: the whole file, released as now - start passes each record's time.
  std::vector<input_event> replay_events_;
  size_t replay_next_ = 0;
  int64_t replay_start_us_ = 0;
  bool replay_started_ = false;
  InputCounters counters_{};
};

}  // namespace gap::teleop
