#include "gap/drivers/dynamixel_backend.hpp"

#include <gap/arm_command_t.hpp>

#include <cmath>
#include <limits>
#include <stdexcept>

#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"

namespace gap::drivers {

namespace x = dxl::xseries;

namespace {
int32_t position_ticks(double q) noexcept {
  if (!std::isfinite(q)) q = 0.0;
  long t = std::lround(q / x::kPositionRadPerTick) + x::kPositionCenterTick;
  if (t < 0) t = 0;
  if (t > 4095) t = 4095;  // position mode range: one turn
  return static_cast<int32_t>(t);
}
int32_t current_units(double amps, double limit) noexcept {
  if (!std::isfinite(amps)) amps = 0.0;
  if (amps > limit) amps = limit;
  if (amps < -limit) amps = -limit;
  return static_cast<int32_t>(std::lround(amps / x::kCurrentAmpPerUnit));
}
}  // namespace

DynamixelBackend::DynamixelBackend(std::unique_ptr<SerialPort> port, DynamixelBackendConfig config)
    : port_(std::move(port)), config_(std::move(config)) {
  if (port_ == nullptr) throw std::invalid_argument("DynamixelBackend: no serial port");
  n_ = static_cast<int>(config_.servos.size());
  if (n_ == 0 || n_ > kMaxActuators)
    throw std::invalid_argument("DynamixelBackend: need 1.." + std::to_string(kMaxActuators) + " servos");
  joints_ = n_ - (config_.has_gripper ? 1 : 0);
  for (int i = 0; i < n_; ++i) temperature_[i] = std::numeric_limits<double>::quiet_NaN();
  for (int i = 0; i < n_; ++i) {
    ids_[i] = config_.servos[static_cast<size_t>(i)].id;
    for (int j = 0; j < i; ++j)
      if (ids_[j] == ids_[i])
        throw std::invalid_argument("DynamixelBackend: id " + std::to_string(ids_[i]) + " used twice");
  }
}

bool DynamixelBackend::send_packet(const uint8_t* packet, size_t size, BusReport* r) noexcept {
  port_->flush_input();  // late bytes of an earlier exchange must not pass for this one
  parser_.reset();
  if (port_->write(packet, size) != IoResult::kOk) {
    r->io_error = true;
    return false;
  }
  ++r->tx_frames;
  return true;
}

DynamixelBackend::Wait DynamixelBackend::wait_bytes(int64_t deadline, size_t* got, BusReport* r) noexcept {
  const int64_t now = monotonic_us();
  if (now >= deadline) return Wait::kDeadline;
  *got = 0;
  const IoResult res = port_->read(rx_, sizeof rx_, deadline - now, got);
  r->wait_us += static_cast<double>(monotonic_us() - now);
  if (res == IoResult::kClosed || res == IoResult::kError) {
    r->io_error = true;
    return Wait::kIoError;
  }
  return Wait::kBytes;
}

bool DynamixelBackend::transact(const uint8_t* packet, size_t size, uint8_t id, int64_t timeout_us,
                                dxl::Packet* out, BusReport* r) noexcept {
  if (!send_packet(packet, size, r)) return false;
  const int64_t deadline = monotonic_us() + timeout_us;
  size_t got = 0;
  for (Wait w; (w = wait_bytes(deadline, &got, r)) != Wait::kDeadline;) {
    if (w == Wait::kIoError) return false;
    for (size_t b = 0; b < got; ++b) {
      const auto ev = parser_.feed(rx_[b]);
      if (ev == dxl::PacketParser::Event::kCrcError) {
        ++r->crc_errors;
        return false;
      }
      if (ev == dxl::PacketParser::Event::kPacket) {
        const dxl::Packet& p = parser_.packet();
        if (p.instruction == dxl::kStatus && p.id == id) {
          ++r->rx_frames;
          *out = p;
          return true;
        }
      }
    }
  }
  ++r->timeouts;
  return false;
}

template <class Accept>
bool DynamixelBackend::sync_read(uint16_t address, uint16_t length, bool* got, BusReport* r,
                                 Accept accept) noexcept {
  for (int i = 0; i < n_; ++i) got[i] = false;
  const size_t size = dxl::build_sync_read(address, length, ids_, static_cast<size_t>(n_), tx_, sizeof tx_);
  if (!send_packet(tx_, size, r)) return false;
  int remaining = n_;
  const int64_t deadline = monotonic_us() + config_.reply_timeout_us;
  size_t count = 0;
  while (remaining > 0) {
    const Wait w = wait_bytes(deadline, &count, r);
    if (w == Wait::kIoError) return false;
    if (w == Wait::kDeadline) break;
    for (size_t b = 0; b < count; ++b) {
      const auto ev = parser_.feed(rx_[b]);
      if (ev == dxl::PacketParser::Event::kCrcError) ++r->crc_errors;
      if (ev != dxl::PacketParser::Event::kPacket) continue;
      const dxl::Packet& p = parser_.packet();
      if (p.instruction != dxl::kStatus) continue;
      const int i = index_of(p.id);
      if (i < 0 || got[i] || !accept(i, p)) continue;
      got[i] = true;
      ++r->rx_frames;
      --remaining;
    }
  }
  return true;
}

int DynamixelBackend::index_of(uint8_t id) const noexcept {
  for (int i = 0; i < n_; ++i)
    if (ids_[i] == id) return i;
  return -1;
}

bool DynamixelBackend::take_state(int i, const dxl::Packet& p, ActuatorFeedback* fb) noexcept {
  if (p.size < x::kStateBlockLength || (p.error & 0x7F) != 0) return false;
  decode_state(i, p.params, fb);
  alert_[i] = (p.error & dxl::kErrorAlert) != 0;
  return true;
}

bool DynamixelBackend::ensure(uint8_t id, uint16_t address, uint32_t value, size_t bytes,
                              BusReport* r) noexcept {
  // EEPROM cells wear out: read first, write only what differs.
  const size_t s = dxl::build_read(id, address, static_cast<uint16_t>(bytes), tx_, sizeof tx_);
  dxl::Packet p;
  if (transact(tx_, s, id, config_.retry_timeout_us, &p, r) && (p.error & 0x7F) == 0 && p.size >= bytes) {
    uint32_t have = 0;
    for (size_t i = 0; i < bytes; ++i) have |= uint32_t{p.params[i]} << (8 * i);
    if (have == value) return true;
  }
  return write1(id, address, value, bytes, r);
}

bool DynamixelBackend::write1(uint8_t id, uint16_t address, uint32_t value, size_t bytes,
                              BusReport* r) noexcept {
  uint8_t v[4];
  dxl::put_u32(v, value);
  const size_t size = dxl::build_write(id, address, v, bytes, tx_, sizeof tx_);
  dxl::Packet p;
  if (!transact(tx_, size, id, config_.retry_timeout_us, &p, r)) return false;
  return (p.error & 0x7F) == 0;
}

void DynamixelBackend::sync_write(uint16_t address, uint16_t length, const uint8_t* data,
                                  size_t count, size_t first, BusReport* r) noexcept {
  const size_t size = dxl::build_sync_write(address, length, ids_ + first, data, count, tx_, sizeof tx_);
  if (size == 0) return;
  if (port_->write(tx_, size) != IoResult::kOk) {
    r->io_error = true;
    return;
  }
  ++r->tx_frames;
}

void DynamixelBackend::decode_state(int i, const uint8_t* p, ActuatorFeedback* fb) noexcept {
  const auto current = static_cast<int16_t>(dxl::get_u16(p));
  const auto velocity = static_cast<int32_t>(dxl::get_u32(p + 2));
  const auto position = static_cast<int32_t>(dxl::get_u32(p + 6));
  ActuatorFeedback& f = fb[i];
  f.valid = true;
  f.q = static_cast<double>(position - x::kPositionCenterTick) * x::kPositionRadPerTick;
  f.dq = static_cast<double>(velocity) * x::kVelocityRadPerSecPerUnit;
  f.tau = static_cast<double>(current) * x::kCurrentAmpPerUnit *
          config_.servos[static_cast<size_t>(i)].torque_constant;
  f.temperature = temperature_[i];
}

void DynamixelBackend::read_state(ActuatorFeedback* fb, BusReport* r) noexcept {
  for (int i = 0; i < n_; ++i) {
    fb[i].valid = false;
    fb[i].error = 0;
    alert_[i] = false;
  }
  if (!sync_read(x::kStateBlockAddress, x::kStateBlockLength, got_, r,
                 [&](int i, const dxl::Packet& p) noexcept { return take_state(i, p, fb); }))
    return;
  retry_missing(fb, r);
  read_alerts(fb, r);
}

void DynamixelBackend::retry_missing(ActuatorFeedback* fb, BusReport* r) noexcept {
  // One servo at a time (a lost or corrupt status packet).
  for (int i = 0; i < n_; ++i) {
    for (int attempt = 0; !got_[i] && attempt < config_.retries; ++attempt) {
      ++r->retries;
      const size_t s = dxl::build_read(ids_[i], x::kStateBlockAddress, x::kStateBlockLength, tx_, sizeof tx_);
      dxl::Packet p;
      if (transact(tx_, s, ids_[i], config_.retry_timeout_us, &p, r) && take_state(i, p, fb)) got_[i] = true;
    }
    if (!got_[i]) ++r->timeouts;
  }
}

void DynamixelBackend::read_alerts(ActuatorFeedback* fb, BusReport* r) noexcept {
  // Alert bit: read what the hardware error is.
  for (int i = 0; i < n_; ++i) {
    if (!alert_[i]) {
      hw_error_[i] = 0;
      continue;
    }
    const size_t s = dxl::build_read(ids_[i], x::kHardwareErrorStatus, 1, tx_, sizeof tx_);
    dxl::Packet p;
    int32_t code = dxl::kErrorAlert;  // alert without a readable register
    if (transact(tx_, s, ids_[i], config_.retry_timeout_us, &p, r) && p.size >= 1 && p.params[0] != 0)
      code = p.params[0];
    hw_error_[i] = code;
    fb[i].error = code;
  }
}

void DynamixelBackend::power_on(ActuatorFeedback* fb, BusReport* r) noexcept {
  engaged_ = false;
  for (int i = 0; i < n_; ++i) data_[i] = 0;
  sync_write(x::kTorqueEnable, 1, data_, static_cast<size_t>(n_), 0, r);  // off: EEPROM is writable
  if (config_.configure) {
    const uint8_t mode = config_.control == DxlControl::kCurrent ? x::kModeCurrent : x::kModePosition;
    for (int i = 0; i < joints_; ++i)
      if (!ensure(ids_[i], x::kOperatingMode, mode, 1, r))
        rt_log(LogLevel::kWarn, "servo %d: could not set the operating mode", ids_[i]);
    if (config_.has_gripper) {
      const int g = n_ - 1;
      const DxlServo& s = config_.servos[static_cast<size_t>(g)];
      const auto limit = static_cast<uint32_t>(current_units(s.current_limit, s.current_limit));
      if (!ensure(ids_[g], x::kOperatingMode, x::kModeCurrentBasedPosition, 1, r) ||
          !ensure(ids_[g], x::kCurrentLimit, limit, 2, r))
        rt_log(LogLevel::kWarn, "gripper servo %d: could not configure it", ids_[g]);
    }
  }
  read_state(fb, r);
}

void DynamixelBackend::write_gains(const ActuatorCommand* cmd, bool force, BusReport* r) noexcept {
  bool change = force;
  for (int i = 0; i < joints_; ++i) {
    const bool damp = cmd != nullptr && cmd[i].kp == 0.0 && cmd[i].kd > 0.0;
    change = change || damp != damping_[i];
    damping_[i] = damp;
  }
  if (!change) return;
  // D, I, P are adjacent (80, 82, 84): one sync write of 6 bytes a servo.
  for (int i = 0; i < joints_; ++i) {
    const DxlGains& g = damping_[i] ? config_.damping_gains : config_.position_gains;
    dxl::put_u16(data_ + 6 * i, g.d);
    dxl::put_u16(data_ + 6 * i + 2, damping_[i] ? 0 : g.i);
    dxl::put_u16(data_ + 6 * i + 4, g.p);
  }
  sync_write(x::kPositionDGain, 6, data_, static_cast<size_t>(joints_), 0, r);
}

void DynamixelBackend::engage(const ActuatorCommand* hold, BusReport* r) noexcept {
  // Position control: the holding gains (a damping left over from before is gone).
  if (config_.control == DxlControl::kPosition) write_gains(nullptr, true, r);
  // Goal = where the servo is now, then torque on: no jump.
  for (int i = 0; i < n_; ++i) dxl::put_u32(data_ + 4 * i, static_cast<uint32_t>(position_ticks(hold[i].q)));
  if (config_.control == DxlControl::kPosition) {
    sync_write(x::kGoalPosition, 4, data_, static_cast<size_t>(n_), 0, r);
  } else {
    for (int i = 0; i < joints_; ++i) dxl::put_u16(data_ + 2 * i, 0);
    sync_write(x::kGoalCurrent, 2, data_, static_cast<size_t>(joints_), 0, r);
    if (config_.has_gripper) {
      dxl::put_u32(data_, static_cast<uint32_t>(position_ticks(hold[n_ - 1].q)));
      sync_write(x::kGoalPosition, 4, data_, 1, static_cast<size_t>(n_ - 1), r);
    }
  }
  if (config_.has_gripper) {
    const DxlServo& s = config_.servos[static_cast<size_t>(n_ - 1)];
    dxl::put_u16(data_, static_cast<uint32_t>(current_units(s.current_limit, s.current_limit)));
    sync_write(x::kGoalCurrent, 2, data_, 1, static_cast<size_t>(n_ - 1), r);
  }
  for (int i = 0; i < n_; ++i) data_[i] = 1;
  sync_write(x::kTorqueEnable, 1, data_, static_cast<size_t>(n_), 0, r);
  engaged_ = true;
}

void DynamixelBackend::power_off(ActuatorFeedback* fb, BusReport* r) noexcept {
  for (int i = 0; i < n_; ++i) data_[i] = 0;
  sync_write(x::kTorqueEnable, 1, data_, static_cast<size_t>(n_), 0, r);
  engaged_ = false;
  read_state(fb, r);
}

void DynamixelBackend::clear_errors(BusReport* r) noexcept {
  for (int i = 0; i < n_; ++i) {
    if (hw_error_[i] == 0) continue;
    const size_t s = dxl::build_reboot(ids_[i], tx_, sizeof tx_);
    dxl::Packet p;
    transact(tx_, s, ids_[i], config_.retry_timeout_us, &p, r);
    hw_error_[i] = 0;
    engaged_ = false;  // a rebooted servo comes back with torque off
  }
}

void DynamixelBackend::exchange(const ActuatorCommand* cmd, bool powered, ActuatorFeedback* fb,
                                BusReport* r) noexcept {
  if (powered && engaged_) {
    if (config_.control == DxlControl::kPosition) {
      write_gains(cmd, false, r);
      for (int i = 0; i < n_; ++i)
        dxl::put_u32(data_ + 4 * i, static_cast<uint32_t>(position_ticks(cmd[i].q)));
      sync_write(x::kGoalPosition, 4, data_, static_cast<size_t>(n_), 0, r);
    } else {
      for (int i = 0; i < joints_; ++i) {
        const ActuatorCommand& c = cmd[i];
        const ActuatorFeedback& m = last_[i];
        const double tau = c.kp * (c.q - m.q) + c.kd * (c.dq - m.dq) + c.tau;
        const DxlServo& s = config_.servos[static_cast<size_t>(i)];
        const int32_t u = current_units(tau / s.torque_constant, s.current_limit);
        dxl::put_u16(data_ + 2 * i, static_cast<uint32_t>(u) & 0xFFFFu);
      }
      sync_write(x::kGoalCurrent, 2, data_, static_cast<size_t>(joints_), 0, r);
      if (config_.has_gripper) {
        dxl::put_u32(data_, static_cast<uint32_t>(position_ticks(cmd[n_ - 1].q)));
        sync_write(x::kGoalPosition, 4, data_, 1, static_cast<size_t>(n_ - 1), r);
      }
    }
  }
  read_state(fb, r);
  for (int i = 0; i < n_; ++i)
    if (fb[i].valid) last_[i] = fb[i];
  // Temperatures change slowly: one extra 1-byte sync read every temperature_every cycles.
  if (config_.temperature_every > 0 && ++cycles_since_temperature_ >= config_.temperature_every) {
    cycles_since_temperature_ = 0;
    read_temperatures(r);
  }
  for (int i = 0; i < n_; ++i) fb[i].temperature = temperature_[i];
}

void DynamixelBackend::read_temperatures(BusReport* r) noexcept {
  bool got[kMaxActuators];
  sync_read(x::kPresentTemperature, 1, got, r, [this](int i, const dxl::Packet& p) noexcept {
    if (p.size < 1) return false;
    temperature_[i] = static_cast<double>(p.params[0]);
    return true;
  });
}

bool DynamixelBackend::supports_mode(int8_t mode) const noexcept {
  if (config_.control == DxlControl::kCurrent) return true;
  return mode == arm_command_t::MODE_POSITION || mode == arm_command_t::MODE_IMPEDANCE ||
         mode == arm_command_t::MODE_DAMPING;
}

int DynamixelBackend::ping(uint8_t id) noexcept {
  BusReport r;
  const size_t s = dxl::build_ping(id, tx_, sizeof tx_);
  dxl::Packet p;
  if (!transact(tx_, s, id, config_.retry_timeout_us, &p, &r) || p.size < 2) return -1;
  return dxl::get_u16(p.params);
}

size_t DynamixelBackend::cycle_wire_bytes() const noexcept {
  // build_packet: 7 header + 1 instruction + params + 2 CRC (no stuffing assumed).
  const auto n = static_cast<size_t>(n_);
  const auto j = static_cast<size_t>(joints_);
  size_t bytes = 0;
  if (config_.control == DxlControl::kPosition) {
    bytes += 10 + 4 + n * (1 + 4);
  } else {
    bytes += 10 + 4 + j * (1 + 2);
    if (config_.has_gripper) bytes += 10 + 4 + (1 + 4);
  }
  bytes += 10 + 4 + n;                              // sync read
  bytes += n * (10 + 1 + x::kStateBlockLength);     // status packets
  return bytes;
}

}  // namespace gap::drivers
