#include "gap/sim_bridge/bus_log.hpp"

#include <stdexcept>

namespace gap::sim_bridge {

BusLogWriter::BusLogWriter(gap::LcmNode& node) : node_(node) {
  sub_ = node_.lcm().subscribe(".*", &BusLogWriter::on_raw, this);
  sub_->setQueueCapacity(100000);
}

BusLogWriter::~BusLogWriter() { node_.lcm().unsubscribe(sub_); }

void BusLogWriter::open(const std::string& path) {
  file_ = std::make_unique<lcm::LogFile>(path, "w");
  if (!file_->good()) {
    file_.reset();
    throw std::runtime_error("cannot write log " + path);
  }
  events_ = 0;
}

void BusLogWriter::close() { file_.reset(); }

void BusLogWriter::on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
  if (!file_) return;
  lcm::LogEvent ev;
  ev.eventnum = events_++;
  ev.timestamp = utime_;
  ev.channel = channel;
  ev.datalen = static_cast<int32_t>(rbuf->data_size);
  ev.data = rbuf->data;
  file_->writeEvent(&ev);
}

}  // namespace gap::sim_bridge
