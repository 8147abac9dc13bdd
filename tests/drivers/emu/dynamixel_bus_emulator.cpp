#include "dynamixel_bus_emulator.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "gap/common/clock.hpp"

namespace gap::drivers::emu {

namespace x = dxl::xseries;

namespace {
constexpr uint16_t kModelXM430W350 = 1020;
constexpr uint8_t kErrAccess = 7;
constexpr double kServoMaxSpeed = 6.0;    // [rad/s]
constexpr double kInertia = 0.002;        // [kg m^2] reflected at the output
constexpr double kFriction = 0.05;        // [N m s/rad] gearbox, always
constexpr double kBraking = 0.3;          // [N m s/rad] motor windings driven by the H-bridge (torque on, position control)
constexpr double kTorquePerAmp = 1.5;     // [N m/A]
constexpr double kNmPerRadPerP = 20.0 / 800.0;   // Position P Gain 800: 20 N m/rad (100 rad/s with kInertia)
constexpr double kNmSPerRadPerD = 0.3 / 1000.0;  // Position D Gain 1000: as much again as the braking
constexpr uint16_t kDefaultPGain = 800;
}  // namespace

DynamixelBusEmulator::DynamixelBusEmulator(std::vector<EmuServo> servos, DynamixelEmulatorOptions options)
    : opt_(options) {
  for (const auto& e : servos) {
    Servo s;
    s.id = e.id;
    s.q = e.q0;
    dxl::put_u16(s.table + x::kModelNumber, kModelXM430W350);
    s.table[7] = e.id;
    s.table[x::kOperatingMode] = x::kModePosition;
    dxl::put_u16(s.table + x::kCurrentLimit, 1193);
    dxl::put_u16(s.table + x::kPositionPGain, kDefaultPGain);
    sync_present(s);
    dxl::put_u32(s.table + x::kGoalPosition, dxl::get_u32(s.table + x::kPresentPosition));
    servos_.push_back(s);
  }
  out_.reserve(4096);
}

DynamixelBusEmulator::~DynamixelBusEmulator() {
  if (master_ >= 0) ::close(master_);
  if (slave_keep_ >= 0) ::close(slave_keep_);
  if (!link_.empty()) ::unlink(link_.c_str());
}

std::string DynamixelBusEmulator::open_pty(const std::string& link) {
  int m = -1, s = -1;
  char name[128] = {};
  if (::openpty(&m, &s, name, nullptr, nullptr) < 0)
    throw std::runtime_error(std::string("openpty: ") + std::strerror(errno));
  termios tio{};
  ::tcgetattr(s, &tio);
  ::cfmakeraw(&tio);
  ::tcsetattr(s, TCSANOW, &tio);
  ::fcntl(m, F_SETFL, ::fcntl(m, F_GETFL) | O_NONBLOCK);
  master_ = m;
  slave_keep_ = s;
  if (!link.empty()) {
    ::unlink(link.c_str());
    if (::symlink(name, link.c_str()) < 0)
      throw std::runtime_error("symlink " + link + ": " + std::strerror(errno));
    link_ = link;
  }
  return name;
}

DynamixelBusEmulator::Servo* DynamixelBusEmulator::find(uint8_t id) {
  for (auto& s : servos_)
    if (s.id == id) return &s;
  return nullptr;
}

void DynamixelBusEmulator::sync_present(Servo& s) {
  const auto pos = static_cast<int32_t>(std::lround(s.q / x::kPositionRadPerTick)) + x::kPositionCenterTick;
  const auto vel = static_cast<int32_t>(std::lround(s.dq / x::kVelocityRadPerSecPerUnit));
  dxl::put_u32(s.table + x::kPresentPosition, static_cast<uint32_t>(pos));
  dxl::put_u32(s.table + x::kPresentVelocity, static_cast<uint32_t>(vel));
  s.table[x::kPresentTemperature] = 38;
}

void DynamixelBusEmulator::move(Servo& s) {
  const double dt = opt_.dt_s;
  double current = 0.0;  // [A]
  const bool torque = s.table[x::kTorqueEnable] != 0;
  if (s.stuck) {
    s.dq = 0.0;
  } else {
    const bool current_mode = s.table[x::kOperatingMode] == x::kModeCurrent;
    const auto goal = static_cast<int32_t>(dxl::get_u32(s.table + x::kGoalPosition));
    const double target = (goal - x::kPositionCenterTick) * x::kPositionRadPerTick;
    const double kp = dxl::get_u16(s.table + x::kPositionPGain) * kNmPerRadPerP;
    const double kd = dxl::get_u16(s.table + x::kPositionDGain) * kNmSPerRadPerD;
    const double goal_current = static_cast<int16_t>(dxl::get_u16(s.table + x::kGoalCurrent)) * x::kCurrentAmpPerUnit;
    // Semi-implicit Euler in substeps: stable at P 800 with this inertia.
    constexpr int kSub = 10;
    const double h = dt / kSub;
    for (int k = 0; k < kSub; ++k) {
      double motor = 0.0, damping = kFriction;
      if (torque && current_mode) {
        motor = goal_current * kTorquePerAmp;
      } else if (torque) {
        motor = kp * (target - s.q) - kd * s.dq;
        damping += kBraking;
      }
      s.dq += (motor - damping * s.dq) / kInertia * h;
      s.dq = std::clamp(s.dq, -kServoMaxSpeed, kServoMaxSpeed);
      s.q += s.dq * h;
      current = motor / kTorquePerAmp;
    }
  }
  dxl::put_u16(s.table + x::kPresentCurrent,
               static_cast<uint32_t>(static_cast<int32_t>(std::lround(current / x::kCurrentAmpPerUnit))) & 0xFFFFu);
  sync_present(s);
}

void DynamixelBusEmulator::status(Servo& s, uint8_t error, const uint8_t* data, size_t size) {
  if (s.drop != 0) {
    if (s.drop > 0) --s.drop;
    return;
  }
  if (s.table[x::kHardwareErrorStatus] != 0) error |= dxl::kErrorAlert;
  uint8_t buf[512];
  const size_t n = dxl::build_status(s.id, error, data, size, buf, sizeof buf);
  if (s.corrupt != 0) {
    if (s.corrupt > 0) --s.corrupt;
    buf[n - 1] ^= 0x5A;
  }
  out_.insert(out_.end(), buf, buf + n);
}

void DynamixelBusEmulator::write_table(Servo& s, uint16_t address, const uint8_t* data, size_t size,
                                       bool* access_error) {
  if (address + size > sizeof s.table) {
    *access_error = true;
    return;
  }
  const bool torque_on = s.table[x::kTorqueEnable] != 0;
  if (address < x::kTorqueEnable && torque_on) {  // EEPROM area is locked while torque is on
    *access_error = true;
    return;
  }
  for (size_t i = 0; i < size; ++i) {
    const auto a = static_cast<uint16_t>(address + i);
    if (a == x::kTorqueEnable && data[i] != 0 && s.table[x::kHardwareErrorStatus] != 0) continue;
    if (a == x::kTorqueEnable && data[i] != 0 && !torque_on) {
      const auto goal = static_cast<int32_t>(dxl::get_u32(s.table + x::kGoalPosition));
      const auto present = static_cast<int32_t>(dxl::get_u32(s.table + x::kPresentPosition));
      s.max_jump = std::max(s.max_jump, std::abs(goal - present));
    }
    s.table[a] = data[i];
  }
  if (address <= x::kGoalPosition && address + size >= x::kGoalPosition + 4u && s.table[x::kTorqueEnable] != 0) {
    const auto goal = static_cast<int32_t>(dxl::get_u32(s.table + x::kGoalPosition));
    s.max_goal = std::max(s.max_goal, std::fabs((goal - x::kPositionCenterTick) * x::kPositionRadPerTick));
  }
}

void DynamixelBusEmulator::read_table(Servo& s, uint16_t address, uint16_t length, uint8_t* out) {
  for (uint16_t i = 0; i < length; ++i) {
    const size_t a = size_t{address} + i;
    out[i] = a < sizeof s.table ? s.table[a] : 0;
  }
}

void DynamixelBusEmulator::handle(const dxl::Packet& p, size_t wire_bytes) {
  ++instructions_;
  uint8_t data[256];
  switch (p.instruction) {
    case dxl::kPing: {
      Servo* s = find(p.id);
      if (s == nullptr) break;
      uint8_t d[3] = {s->table[0], s->table[1], 45};
      status(*s, 0, d, 3);
      break;
    }
    case dxl::kRead: {
      Servo* s = find(p.id);
      if (s == nullptr || p.size < 4) break;
      const uint16_t addr = dxl::get_u16(p.params), len = dxl::get_u16(p.params + 2);
      if (len > sizeof data) break;
      read_table(*s, addr, len, data);
      status(*s, 0, data, len);
      break;
    }
    case dxl::kWrite: {
      Servo* s = find(p.id);
      if (s == nullptr || p.size < 2) break;
      bool access = false;
      write_table(*s, dxl::get_u16(p.params), p.params + 2, p.size - 2, &access);
      status(*s, access ? kErrAccess : 0, nullptr, 0);
      break;
    }
    case dxl::kReboot: {
      Servo* s = find(p.id);
      if (s == nullptr) break;
      status(*s, 0, nullptr, 0);
      s->table[x::kHardwareErrorStatus] = 0;
      s->table[x::kTorqueEnable] = 0;
      dxl::put_u16(s->table + x::kPositionPGain, kDefaultPGain);  // RAM back to its defaults
      dxl::put_u16(s->table + x::kPositionIGain, 0);
      dxl::put_u16(s->table + x::kPositionDGain, 0);
      ++s->reboots;
      break;
    }
    case dxl::kSyncRead: {
      if (p.size < 4) break;
      const uint16_t addr = dxl::get_u16(p.params), len = dxl::get_u16(p.params + 2);
      if (len > sizeof data) break;
      for (auto& s : servos_) move(s);  // one cycle of motion per sync read
      for (size_t i = 4; i < p.size; ++i) {
        Servo* s = find(p.params[i]);
        if (s == nullptr) continue;
        read_table(*s, addr, len, data);
        status(*s, 0, data, len);
      }
      break;
    }
    case dxl::kSyncWrite: {
      if (p.size < 4) break;
      const uint16_t addr = dxl::get_u16(p.params), len = dxl::get_u16(p.params + 2);
      for (size_t i = 4; i + 1 + len <= p.size; i += 1 + len) {
        Servo* s = find(p.params[i]);
        if (s == nullptr) continue;
        bool access = false;
        write_table(*s, addr, p.params + i + 1, len, &access);
        ++s->sync_writes;
      }
      break;
    }
    default:
      break;
  }
  flush_replies(wire_bytes);
}

void DynamixelBusEmulator::flush_replies(size_t request_bytes) {
  if (opt_.baud > 0) {
    // The instruction and the replies would have taken this long on the wire.
    const double us = (static_cast<double>(request_bytes) + static_cast<double>(out_.size())) * 10.0 * 1e6 / opt_.baud +
                      (out_.empty() ? 0.0 : static_cast<double>(opt_.return_delay_us));
    const int64_t until = monotonic_us() + static_cast<int64_t>(us);
    while (monotonic_us() < until) {
    }
  } else if (opt_.return_delay_us > 0 && !out_.empty()) {
    const int64_t until = monotonic_us() + opt_.return_delay_us;
    while (monotonic_us() < until) {
    }
  }
  size_t done = 0;
  while (done < out_.size()) {
    const ssize_t n = ::write(master_, out_.data() + done, out_.size() - done);
    if (n > 0) {
      done += static_cast<size_t>(n);
    } else if (n < 0 && errno == EAGAIN) {
      pollfd pw{master_, POLLOUT, 0};
      ::poll(&pw, 1, 10);
    } else if (n < 0 && errno != EINTR) {
      break;
    }
  }
  out_.clear();
}

int DynamixelBusEmulator::poll(int64_t timeout_us) {
  if (master_ < 0) return 0;
  pollfd p{master_, POLLIN, 0};
  const int r = ::poll(&p, 1, static_cast<int>(std::max<int64_t>(timeout_us / 1000, 1)));
  if (r <= 0) return 0;
  if ((p.revents & POLLIN) == 0) {  // POLLHUP: no driver has the slave open right now
    ::usleep(1000);
    return 0;
  }
  uint8_t buf[1024];
  const ssize_t n = ::read(master_, buf, sizeof buf);
  if (n <= 0) return 0;
  int handled = 0;
  std::lock_guard<std::mutex> lock(mutex_);
  for (ssize_t i = 0; i < n; ++i) {
    ++rx_bytes_in_packet_;
    const auto ev = parser_.feed(buf[i]);
    if (ev == dxl::PacketParser::Event::kPacket) {
      handle(parser_.packet(), rx_bytes_in_packet_);
      rx_bytes_in_packet_ = 0;
      ++handled;
    } else if (ev != dxl::PacketParser::Event::kNone) {
      rx_bytes_in_packet_ = 0;
    }
  }
  return handled;
}

void DynamixelBusEmulator::serve() {
  while (!stop_.load()) poll(2000);
}

void DynamixelBusEmulator::drop_replies(uint8_t id, int n) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) s->drop = n;
}
void DynamixelBusEmulator::corrupt_crc(uint8_t id, int n) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) s->corrupt = n;
}
void DynamixelBusEmulator::set_hardware_error(uint8_t id, uint8_t bits) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) {
    s->table[x::kHardwareErrorStatus] = bits;
    if (bits != 0) s->table[x::kTorqueEnable] = 0;  // the servo's shutdown reaction
  }
}
void DynamixelBusEmulator::set_stuck(uint8_t id, bool stuck) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) s->stuck = stuck;
}
void DynamixelBusEmulator::set_position(uint8_t id, double q) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) {
    s->q = q;
    s->dq = 0.0;
    sync_present(*s);
  }
}

void DynamixelBusEmulator::set_velocity(uint8_t id, double dq) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (Servo* s = find(id)) {
    s->dq = dq;
    sync_present(*s);
  }
}

EmuServoView DynamixelBusEmulator::view(uint8_t id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  EmuServoView v;
  for (const auto& s : servos_) {
    if (s.id != id) continue;
    v.q = s.q;
    v.dq = s.dq;
    v.torque = s.table[x::kTorqueEnable] != 0;
    v.mode = s.table[x::kOperatingMode];
    v.goal_position = static_cast<int32_t>(dxl::get_u32(s.table + x::kGoalPosition));
    v.goal_current = static_cast<int16_t>(dxl::get_u16(s.table + x::kGoalCurrent));
    v.current_limit = dxl::get_u16(s.table + x::kCurrentLimit);
    v.p_gain = dxl::get_u16(s.table + x::kPositionPGain);
    v.i_gain = dxl::get_u16(s.table + x::kPositionIGain);
    v.d_gain = dxl::get_u16(s.table + x::kPositionDGain);
    v.hardware_error = s.table[x::kHardwareErrorStatus];
    v.reboots = s.reboots;
    v.sync_writes = s.sync_writes;
    v.max_goal_jump_on_enable = s.max_jump;
    v.max_abs_goal_rad = s.max_goal;
  }
  return v;
}

int64_t DynamixelBusEmulator::instructions() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return instructions_;
}

}  // namespace gap::drivers::emu
