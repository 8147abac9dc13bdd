#pragma once
/// @file input_device.hpp
/// What an operator's input device gives gap-teleop: a held command (velocities, gripper,
/// deadman) and edge-triggered requests (episode marks, gripper open / close / toggle).
/// Keyboard, evdev gamepad and SpaceMouse all implement InputDevice (docs/teleop.md).

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <limits>

namespace gap::teleop {

/// Episode marks from the operator (edges: one per button press).
enum class EpisodeRequest : uint8_t {
  kNone,
  kStart,        ///< EVENT_START
  kStopSuccess,  ///< EVENT_STOP, success = true (none open: relabel the last one a success)
  kStopFailure,  ///< EVENT_STOP, success = false (none open: relabel the last one a failure)
  kDiscard,      ///< EVENT_DISCARD of the open episode (none open: of the last one stopped)
  kToggle,       ///< start if no episode is open, else stop with success (two-button devices)
};

/// Gripper requests (edges); a continuous gripper axis goes through gripper_velocity instead.
enum class GripperRequest : uint8_t { kNone, kOpen, kClose, kToggle };

/// The operator's command as the device holds it now. The device keeps the held part
/// (velocities, deadman) up to date and appends requests; the consumer clears the requests.
struct OperatorCommand {
  Eigen::Vector3d linear = Eigen::Vector3d::Zero();   ///< normalized [-1, 1] per axis
  Eigen::Vector3d angular = Eigen::Vector3d::Zero();  ///< normalized [-1, 1] per axis
  double gripper_velocity = 0.0;                      ///< [-1, 1], positive opens
  /// The device's deadman condition: its deadman button held, or true for a device that has
  /// none (keyboard, a SpaceMouse mapping without one): then only activity counts.
  bool deadman = false;
  /// `deadman` comes from a held button whose release the device reports (evdev), so a
  /// still hand on a held button is input (teleop.held_button_is_input).
  bool deadman_is_button = false;
  /// Teleop-clock time [us] of the last accepted input event (mapped codes and known keys
  /// only: garbage does not keep the deadman alive).
  int64_t last_event_us = std::numeric_limits<int64_t>::min();
  bool device_ok = true;  ///< false while the device is unplugged / unreadable
  /// Absolute joint targets in the follower's joint order (a leader arm): num_joints > 0
  /// makes the node publish KIND_JOINT chunks instead of integrating velocities.
  static constexpr int kMaxJointTargets = 16;
  int num_joints = 0;
  std::array<double, kMaxJointTargets> joint_q{};  ///< [rad]
  double gripper_opening = -1.0;  ///< absolute gripper target in [0, 1]; < 0: none
  bool quit = false;      ///< the operator asked gap-teleop to end

  static constexpr int kMaxRequests = 16;
  std::array<EpisodeRequest, kMaxRequests> episode_requests{};
  int num_episode_requests = 0;
  GripperRequest gripper_request = GripperRequest::kNone;  ///< the newest since the last clear

  void push_episode(EpisodeRequest r) noexcept {
    if (num_episode_requests < kMaxRequests) episode_requests[static_cast<size_t>(num_episode_requests++)] = r;
  }
  void clear_requests() noexcept {
    num_episode_requests = 0;
    gripper_request = GripperRequest::kNone;
  }
  /// Everything held back to rest (velocities zero, deadman released); requests kept.
  void release() noexcept {
    linear.setZero();
    angular.setZero();
    gripper_velocity = 0.0;
    deadman = false;
  }
};

/// Counters of one device, totals since start.
struct InputCounters {
  uint64_t events = 0;        ///< records / keys read
  uint64_t accepted = 0;      ///< of those, mapped ones that changed or refreshed the command
  uint64_t ignored = 0;       ///< unknown types, unmapped codes, unknown keys
  uint64_t truncated = 0;     ///< incomplete records (a stream or file ending mid-record)
  uint64_t sync_dropped = 0;  ///< SYN_DROPPED: the kernel's queue overflowed, state released
  uint64_t read_errors = 0;   ///< failed reads (an unplugged device)
  uint64_t reopens = 0;       ///< successful reopen after a loss
};

/// One input device. poll() never blocks and allocates nothing.
class InputDevice {
 public:
  virtual ~InputDevice() = default;
  /// Reads everything pending at `now_us` (the teleop clock) and updates *cmd.
  virtual void poll(int64_t now_us, OperatorCommand* cmd) noexcept = 0;
  /// A replay reached its end or a stream was closed: nothing more will come.
  virtual bool finished() const noexcept { return false; }
  virtual const InputCounters& counters() const noexcept = 0;
  /// "keyboard", "evdev", "evdev-replay".
  virtual const char* kind() const noexcept = 0;
};

}  // namespace gap::teleop

namespace gap::teleop {

/// Two devices as one: the motion (held state) from `primary`, the episode marks, gripper
/// requests and quit of both. For a device without buttons (a leader arm) beside a keyboard.
class MarksFrom final : public InputDevice {
 public:
  MarksFrom(InputDevice& primary, InputDevice& marks) noexcept : primary_(primary), marks_(marks) {}
  void poll(int64_t now_us, OperatorCommand* cmd) noexcept override {
    primary_.poll(now_us, cmd);
    marks_.poll(now_us, &scratch_);
    for (int i = 0; i < scratch_.num_episode_requests; ++i)
      cmd->push_episode(scratch_.episode_requests[static_cast<size_t>(i)]);
    if (scratch_.gripper_request != GripperRequest::kNone) cmd->gripper_request = scratch_.gripper_request;
    cmd->quit = cmd->quit || scratch_.quit;
    scratch_.clear_requests();
  }
  bool finished() const noexcept override { return primary_.finished(); }
  const InputCounters& counters() const noexcept override { return primary_.counters(); }
  const char* kind() const noexcept override { return primary_.kind(); }

 private:
  InputDevice& primary_;
  InputDevice& marks_;
  OperatorCommand scratch_{};
};

}  // namespace gap::teleop
