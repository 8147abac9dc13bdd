#pragma once
/// @file leader_arm_device.hpp
/// A leader arm (the low-cost ALOHA / Koch style): a second chain of Dynamixel servos, torque
/// off, moved by the operator's hand; its joint angles, mapped to the follower's joints
/// (direction, zero offset) are the targets of KIND_JOINT chunks. Library gap::teleop_leader
/// (links gap::drivers for the Protocol 2.0 bus code), apart from gap::teleop, which needs
/// gap::common only.
///
/// The deadman of a leader arm is the bus: every complete read is input, a chain that stops
/// answering (unplugged, powered off) is silence, and the node's deadman_timeout_s stops the
/// chunks. The node engages only once every follower joint is within
/// teleop.joint_sync_tolerance_rad of the leader's, so a leader held elsewhere never sweeps
/// the follower over.

#include <array>
#include <memory>

#include "gap/teleop/input_device.hpp"
#include "gap/teleop/teleop_config.hpp"

namespace gap::drivers {
class DynamixelBackend;
struct ActuatorFeedback;
struct ActuatorCommand;
}  // namespace gap::drivers

namespace gap::teleop_leader {

class LeaderArmDevice final : public gap::teleop::InputDevice {
 public:
  /// Opens the port and switches the chain's torque off. @throws gap::ConfigError for a bad
  /// configuration (ids, sizes), std::runtime_error if the port cannot be opened.
  explicit LeaderArmDevice(const gap::teleop::LeaderArmConfig& config);
  ~LeaderArmDevice() override;
  LeaderArmDevice(const LeaderArmDevice&) = delete;
  LeaderArmDevice& operator=(const LeaderArmDevice&) = delete;

  void poll(int64_t now_us, gap::teleop::OperatorCommand* cmd) noexcept override;
  const gap::teleop::InputCounters& counters() const noexcept override { return counters_; }
  const char* kind() const noexcept override { return "leader"; }

 private:
  gap::teleop::LeaderArmConfig config_;
  std::unique_ptr<gap::drivers::DynamixelBackend> bus_;
  int joints_ = 0;
  bool has_gripper_ = false;
  std::array<double, gap::teleop::OperatorCommand::kMaxJointTargets> direction_{};
  std::array<double, gap::teleop::OperatorCommand::kMaxJointTargets> offset_{};
  std::unique_ptr<gap::drivers::ActuatorFeedback[]> feedback_;
  std::unique_ptr<gap::drivers::ActuatorCommand[]> idle_;  ///< unused: the chain is never powered
  int64_t next_read_us_ = 0;
  gap::teleop::InputCounters counters_{};
};

}  // namespace gap::teleop_leader
