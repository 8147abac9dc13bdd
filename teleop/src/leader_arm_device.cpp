#include "gap/teleop_leader/leader_arm_device.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "gap/drivers/dynamixel_backend.hpp"
#include "gap/drivers/transport.hpp"

namespace gap::teleop_leader {

LeaderArmDevice::LeaderArmDevice(const gap::teleop::LeaderArmConfig& config) : config_(config) {
  const std::string src = "teleop.leader";
  joints_ = static_cast<int>(config_.ids.size());
  has_gripper_ = config_.gripper_id > 0;
  if (joints_ < 1 || joints_ > gap::teleop::OperatorCommand::kMaxJointTargets ||
      joints_ + (has_gripper_ ? 1 : 0) > gap::drivers::kMaxActuators)
    throw gap::ConfigError(src, src + ".ids", "1 to " + std::to_string(gap::drivers::kMaxActuators - 1) + " joints");
  if (!config_.direction.empty() && config_.direction.size() != config_.ids.size())
    throw gap::ConfigError(src, src + ".direction", "one entry per id (or none)");
  if (!config_.zero_offset.empty() && config_.zero_offset.size() != config_.ids.size())
    throw gap::ConfigError(src, src + ".zero_offset", "one entry per id (or none)");
  if (config_.port.empty()) throw gap::ConfigError(src, src + ".port", "no serial port given (--device or teleop.leader.port)");
  if (has_gripper_ && config_.gripper_open_rad == config_.gripper_closed_rad)
    throw gap::ConfigError(src, src + ".gripper_open_rad", "must differ from gripper_closed_rad");
  gap::drivers::DynamixelBackendConfig bc;
  std::set<int> seen;
  for (size_t j = 0; j < config_.ids.size(); ++j) {
    const double id = config_.ids[j];
    if (id != std::floor(id) || !seen.insert(static_cast<int>(id)).second)
      throw gap::ConfigError(src, src + ".ids", "whole, distinct ids");
    gap::drivers::DxlServo servo;
    servo.id = static_cast<uint8_t>(id);
    bc.servos.push_back(servo);
    direction_[j] = config_.direction.empty() ? 1.0 : (config_.direction[j] < 0 ? -1.0 : 1.0);
    offset_[j] = config_.zero_offset.empty() ? 0.0 : config_.zero_offset[j];
  }
  if (has_gripper_) {
    if (!seen.insert(config_.gripper_id).second) throw gap::ConfigError(src, src + ".gripper_id", "also a joint id");
    gap::drivers::DxlServo g;
    g.id = static_cast<uint8_t>(config_.gripper_id);
    bc.servos.push_back(g);
    bc.has_gripper = true;
  }
  bc.configure = false;  // the leader's servos are only read: no operating modes written
  bc.reply_timeout_us = static_cast<int64_t>(config_.reply_timeout_ms * 1e3);
  bc.temperature_every = 0;
  gap::drivers::SerialOptions so;
  so.baud = config_.baud;
  auto port = std::make_unique<gap::drivers::SerialPort>(config_.port, so);
  bus_ = std::make_unique<gap::drivers::DynamixelBackend>(std::move(port), bc);
  const size_t n = bc.servos.size();
  feedback_ = std::make_unique<gap::drivers::ActuatorFeedback[]>(n);
  idle_ = std::make_unique<gap::drivers::ActuatorCommand[]>(n);
  gap::drivers::BusReport report;
  bus_->power_off(feedback_.get(), &report);  // torque off: the operator moves it by hand
}

LeaderArmDevice::~LeaderArmDevice() = default;

void LeaderArmDevice::poll(int64_t now_us, gap::teleop::OperatorCommand* cmd) noexcept {
  cmd->deadman = true;  // the bus is the deadman: silence stops the chunks (deadman_timeout_s)
  cmd->deadman_is_button = false;
  cmd->linear.setZero();
  cmd->angular.setZero();
  cmd->gripper_velocity = 0.0;
  if (now_us < next_read_us_) return;
  next_read_us_ = now_us + static_cast<int64_t>(config_.read_period_ms * 1e3);
  gap::drivers::BusReport report;
  bus_->exchange(idle_.get(), false, feedback_.get(), &report);  // not powered: read only
  ++counters_.events;
  if (report.io_error) ++counters_.read_errors;
  const int n = joints_ + (has_gripper_ ? 1 : 0);
  for (int i = 0; i < n; ++i) {
    if (!feedback_[static_cast<size_t>(i)].valid || !std::isfinite(feedback_[static_cast<size_t>(i)].q)) {
      ++counters_.ignored;  // a servo did not answer: the whole reading waits for the next one
      return;
    }
  }
  ++counters_.accepted;
  cmd->last_event_us = now_us;
  cmd->num_joints = joints_;
  for (int j = 0; j < joints_; ++j) {
    const auto jj = static_cast<size_t>(j);
    cmd->joint_q[jj] = direction_[jj] * (feedback_[jj].q - offset_[jj]);
  }
  if (has_gripper_) {
    const double q = feedback_[static_cast<size_t>(joints_)].q;
    cmd->gripper_opening =
        std::clamp((q - config_.gripper_closed_rad) / (config_.gripper_open_rad - config_.gripper_closed_rad), 0.0, 1.0);
  }
}

}  // namespace gap::teleop_leader
