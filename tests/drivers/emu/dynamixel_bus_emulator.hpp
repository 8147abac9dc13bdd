#pragma once
/// @file dynamixel_bus_emulator.hpp
/// A Dynamixel Protocol 2.0 bus of X-series servos for tests, benchmarks and bring-up by hand
/// (gap-emu-dynamixel), on the master side of a pty. Each servo has a control table
/// (model number, operating mode, current limit, torque enable, hardware error status,
/// goal current / position, present current / velocity / position); the emulator answers
/// PING, READ, WRITE, SYNC READ, SYNC WRITE and REBOOT, refuses EEPROM writes while torque
/// is on (access error), and moves the servos once per SYNC READ (fixed step: deterministic).
/// Each servo is a rotor (reflected inertia, viscous friction). Position control is a PD loop
/// on the Position P / D Gain registers (P 800, the X-series default, is stiff; P 0 leaves
/// only D and the braking of a motor driven at zero PWM, so a push is not pulled back);
/// current control applies goal current x torque constant. Torque off: friction only.
/// Optionally it waits out the wire time of each exchange at a given baud rate, so the
/// achieved cycle rate over a pty is the one a real bus would allow.
/// Faults on request: dropped status packets, corrupted CRC, a hardware error (alert bit;
/// torque switches off, as real servos do), a stuck servo.

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

#include "gap/drivers/dynamixel_protocol.hpp"

namespace gap::drivers::emu {

struct EmuServo {
  uint8_t id = 1;
  double q0 = 0.0;  ///< [rad] starting angle (0 = tick 2048)
};

struct DynamixelEmulatorOptions {
  int baud = 0;                 ///< > 0: wait out the wire time of every exchange at this rate
  int64_t return_delay_us = 0;  ///< the servos' Return Delay Time
  double dt_s = 0.001;          ///< servo motion per SYNC READ
};

struct EmuServoView {
  double q = 0.0, dq = 0.0;
  bool torque = false;
  uint8_t mode = 3;
  int32_t goal_position = 2048;
  int16_t goal_current = 0;
  uint16_t current_limit = 0;
  uint16_t p_gain = 0, i_gain = 0, d_gain = 0;  ///< Position P / I / D Gain registers
  uint8_t hardware_error = 0;
  int reboots = 0;
  int64_t sync_writes = 0;
  int32_t max_goal_jump_on_enable = 0;  ///< |goal - present| [ticks] when torque went on
  double max_abs_goal_rad = 0.0;        ///< largest |goal position| written while torque was on
};

class DynamixelBusEmulator {
 public:
  DynamixelBusEmulator(std::vector<EmuServo> servos, DynamixelEmulatorOptions options = {});
  ~DynamixelBusEmulator();

  /// Create a pty; the emulator keeps the master. @return the slave's path (/dev/pts/N).
  /// If `link` is not empty a symlink with that name points at the slave.
  std::string open_pty(const std::string& link = "");
  /// Handle bytes for up to timeout_us. @return packets handled.
  int poll(int64_t timeout_us);
  void serve();
  void stop() noexcept { stop_.store(true); }

  void drop_replies(uint8_t id, int n);
  void corrupt_crc(uint8_t id, int n);
  void set_hardware_error(uint8_t id, uint8_t bits);
  void set_stuck(uint8_t id, bool stuck);
  void set_position(uint8_t id, double q);
  /// Kick a servo: its velocity becomes dq (a push by hand).
  void set_velocity(uint8_t id, double dq);
  EmuServoView view(uint8_t id) const;
  int64_t instructions() const;

 private:
  struct Servo {
    uint8_t id = 1;
    uint8_t table[256] = {};
    double q = 0.0, dq = 0.0;
    int drop = 0, corrupt = 0;
    bool stuck = false;
    int reboots = 0;
    int64_t sync_writes = 0;
    int32_t max_jump = 0;
    double max_goal = 0.0;
  };
  Servo* find(uint8_t id);
  void handle(const dxl::Packet& p, size_t wire_bytes);
  void status(Servo& s, uint8_t error, const uint8_t* data, size_t size);
  void write_table(Servo& s, uint16_t address, const uint8_t* data, size_t size, bool* access_error);
  void read_table(Servo& s, uint16_t address, uint16_t length, uint8_t* out);
  void sync_present(Servo& s);
  void move(Servo& s);
  void flush_replies(size_t request_bytes);

  mutable std::mutex mutex_;
  std::vector<Servo> servos_;
  DynamixelEmulatorOptions opt_;
  int master_ = -1;
  int slave_keep_ = -1;  // keeps the pty alive while no driver has it open
  std::string link_;
  dxl::PacketParser parser_;
  std::vector<uint8_t> out_;
  size_t rx_bytes_in_packet_ = 0;
  int64_t instructions_ = 0;
  std::atomic<bool> stop_{false};
};

}  // namespace gap::drivers::emu
