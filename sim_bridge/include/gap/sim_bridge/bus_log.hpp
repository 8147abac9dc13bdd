#pragma once
/// @file bus_log.hpp
/// BusLogWriter: records every message on an in-process LcmNode (memq://) into a standard
/// LCM log (lcm::LogFile: readable by lcm-logplayer, lcm-spy's log view and gap-train
/// dataset), stamped with the time the owner sets (sim time in lockstep). Used by gap-collect
/// for demonstrations and by gap-eval --record for rollouts.

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <memory>
#include <string>

#include "gap/common/lcm_node.hpp"

namespace gap::sim_bridge {

class BusLogWriter {
 public:
  /// Subscribes to every channel of `node` (which must outlive the writer).
  explicit BusLogWriter(gap::LcmNode& node);
  ~BusLogWriter();
  BusLogWriter(const BusLogWriter&) = delete;
  BusLogWriter& operator=(const BusLogWriter&) = delete;

  /// Starts a new log at `path` (replaced). @throws std::runtime_error if it cannot be written.
  void open(const std::string& path);
  /// Closes the current log (messages are dropped until the next open()).
  void close();
  /// The timestamp of the events written from now on [us].
  void set_time(int64_t utime) noexcept { utime_ = utime; }
  /// Events written to the current log.
  int64_t events() const noexcept { return events_; }

 private:
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& channel);
  gap::LcmNode& node_;
  lcm::Subscription* sub_ = nullptr;
  std::unique_ptr<lcm::LogFile> file_;
  int64_t utime_ = 0;
  int64_t events_ = 0;
};

}  // namespace gap::sim_bridge
