#pragma once
/// @file can_backend.hpp
/// The bus work of gap-driver-can: MIT-mode actuators on one or more CanTransports (one
/// 1 Mbit/s bus carries about six request / reply pairs a millisecond: 1 kHz with more
/// actuators needs them split over buses, which then run in parallel). Each cycle sends one
/// command frame per actuator on its bus, then collects the replies from all buses until all
/// arrived or the reply deadline passed. Error frames (CAN_ERR_FLAG) are counted; bus-off
/// (CAN_ERR_BUSOFF) is reported so the driver latches a fault. Frames that match no
/// actuator or do not decode count as corrupt (BusReport::crc_errors).

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gap/drivers/backend.hpp"
#include "gap/drivers/mit_protocol.hpp"
#include "gap/drivers/transport.hpp"

namespace gap::drivers {

/// One actuator on the bus.
struct CanActuator {
  uint32_t can_id = 1;            ///< command id (standard 11-bit)
  uint32_t master_id = 0;         ///< the id it replies on (CubeMars: 0 = the host by default)
  mit::ActuatorModel model{};     ///< ranges and reply layout
  int bus = 0;                    ///< index into the backend's transports
};

struct CanBackendConfig {
  std::vector<CanActuator> actuators;  ///< joints in robot order, then the gripper if any
  int64_t reply_timeout_us = 800;      ///< wait for replies this long after sending [us]
};

class CanBackend final : public Backend {
 public:
  /// @throws std::invalid_argument on an empty or oversized actuator list, duplicate ids on
  ///         one bus, or a bus index without a transport.
  CanBackend(std::vector<std::unique_ptr<CanTransport>> transports, CanBackendConfig config);
  /// One bus.
  CanBackend(std::unique_ptr<CanTransport> transport, CanBackendConfig config);

  int num_actuators() const noexcept override { return static_cast<int>(config_.actuators.size()); }
  void power_on(ActuatorFeedback* fb, BusReport* report) noexcept override;
  void engage(const ActuatorCommand* hold, BusReport* report) noexcept override;
  void power_off(ActuatorFeedback* fb, BusReport* report) noexcept override;
  void exchange(const ActuatorCommand* cmd, bool powered, ActuatorFeedback* fb,
                BusReport* report) noexcept override;
  void clear_errors(BusReport* report) noexcept override;
  const char* kind() const noexcept override { return "can"; }
  /// The transports' names joined with ",".
  std::string bus_name() const override;
  int num_buses() const noexcept { return static_cast<int>(transports_.size()); }
  /// Replies that arrived after their cycle's deadline (dropped at the next cycle).
  int64_t late_frames() const noexcept { return late_; }

 private:
  void send_special(mit::Special which, BusReport* report) noexcept;
  /// Collect replies until all `expected` arrived or the deadline passed.
  void collect(ActuatorFeedback* fb, BusReport* report) noexcept;
  void handle_frame(int bus, const can_frame& f, ActuatorFeedback* fb, BusReport* report) noexcept;
  void send(int actuator, const can_frame& f, BusReport* report) noexcept;

  std::vector<std::unique_ptr<CanTransport>> transports_;
  CanBackendConfig config_;
  std::vector<bool> sent_;  // sized once
  int64_t late_ = 0;
};

}  // namespace gap::drivers
