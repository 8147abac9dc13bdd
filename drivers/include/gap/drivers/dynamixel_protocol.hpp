#pragma once
/// @file dynamixel_protocol.hpp
/// ROBOTIS Dynamixel Protocol 2.0 as pure functions on byte buffers: CRC-16, byte stuffing,
/// instruction packets (ping, read, write, sync read, sync write, reboot) and an incremental
/// packet parser. No I/O, no allocation, no exceptions: every builder writes into a
/// caller's buffer and returns the packet size (0 if the buffer is too small).
///
/// Packet: `FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H`, where LEN counts
/// INST + (stuffed) params + CRC, and the CRC-16 (polynomial 0x8005, initial value 0, not
/// reflected) covers everything from the first header byte to the last parameter. Stuffing:
/// inside INST..params, each `FF FF FD` is followed by an extra `FD`, so a header never
/// appears inside a packet. A status packet has INST = 0x55 followed by an ERROR byte (bit 7:
/// hardware-error alert; bits 0-6: 1 result fail, 2 instruction, 3 CRC, 4 data range,
/// 5 data length, 6 data limit, 7 access).
///
/// Source: ROBOTIS e-manual, "DYNAMIXEL Protocol 2.0" (packet structure, CRC, the example
/// packets used as test vectors in tests/drivers/test_dynamixel_protocol.cpp) and the X-series
/// control tables (XM430-W350, XL430-W250).

#include <cstddef>
#include <cstdint>

namespace gap::drivers::dxl {

inline constexpr uint8_t kBroadcastId = 0xFE;

/// Instructions.
enum Instruction : uint8_t {
  kPing = 0x01,
  kRead = 0x02,
  kWrite = 0x03,
  kReboot = 0x08,
  kStatus = 0x55,
  kSyncRead = 0x82,
  kSyncWrite = 0x83,
};

/// Status packet ERROR byte.
inline constexpr uint8_t kErrorAlert = 0x80;  ///< a hardware error is latched (read address 70)

/// X-series control table (XM430 / XL430 / XM540 share these addresses).
namespace xseries {
inline constexpr uint16_t kModelNumber = 0;       ///< 2 bytes
inline constexpr uint16_t kReturnDelayTime = 9;   ///< 1 byte, 2 us units (EEPROM)
inline constexpr uint16_t kOperatingMode = 11;    ///< 1 byte (EEPROM): see OperatingMode
inline constexpr uint16_t kCurrentLimit = 38;     ///< 2 bytes (EEPROM)
inline constexpr uint16_t kTorqueEnable = 64;     ///< 1 byte
inline constexpr uint16_t kHardwareErrorStatus = 70;  ///< 1 byte: HardwareError bits
inline constexpr uint16_t kPositionDGain = 80;    ///< 2 bytes (RAM: writable with torque on)
inline constexpr uint16_t kPositionIGain = 82;    ///< 2 bytes
inline constexpr uint16_t kPositionPGain = 84;    ///< 2 bytes (X series default 800)
inline constexpr uint16_t kGoalCurrent = 102;     ///< 2 bytes, signed
inline constexpr uint16_t kGoalPosition = 116;    ///< 4 bytes, signed
inline constexpr uint16_t kPresentCurrent = 126;  ///< 2 bytes, signed (load on XL430)
inline constexpr uint16_t kPresentVelocity = 128; ///< 4 bytes, signed
inline constexpr uint16_t kPresentPosition = 132; ///< 4 bytes, signed
inline constexpr uint16_t kPresentTemperature = 146;  ///< 1 byte [deg C]
/// Present current + velocity + position: one contiguous 10-byte block read every cycle.
inline constexpr uint16_t kStateBlockAddress = kPresentCurrent;
inline constexpr uint16_t kStateBlockLength = 10;

enum OperatingMode : uint8_t {
  kModeCurrent = 0,
  kModeVelocity = 1,
  kModePosition = 3,
  kModeExtendedPosition = 4,
  kModeCurrentBasedPosition = 5,
  kModePwm = 16,
};
/// Hardware Error Status bits (address 70).
enum HardwareError : uint8_t {
  kHwInputVoltage = 0x01,
  kHwOverheating = 0x04,
  kHwMotorEncoder = 0x08,
  kHwElectricalShock = 0x10,
  kHwOverload = 0x20,
};

inline constexpr double kPositionRadPerTick = 2.0 * 3.14159265358979323846 / 4096.0;
inline constexpr int32_t kPositionCenterTick = 2048;  ///< 180 deg: our joint zero
inline constexpr double kVelocityRadPerSecPerUnit = 0.229 * 2.0 * 3.14159265358979323846 / 60.0;
inline constexpr double kCurrentAmpPerUnit = 0.00269;  ///< XM430: 2.69 mA per unit
}  // namespace xseries

/// Baud-rate register value (address 8) for a rate in bit/s, or -1 if the servos have none.
int baud_register_value(int baud) noexcept;

/// CRC-16 of Protocol 2.0 (table built at compile time from polynomial 0x8005).
uint16_t crc16(const uint8_t* data, size_t size, uint16_t crc = 0) noexcept;

/// Copy `size` bytes to `out`, inserting FD after each FF FF FD. @return bytes written, 0 if
/// `capacity` is too small (at most size + size / 3 bytes are needed).
size_t stuff(const uint8_t* in, size_t size, uint8_t* out, size_t capacity) noexcept;
/// Remove stuffing in place. @return the new size.
size_t unstuff(uint8_t* data, size_t size) noexcept;

/// Build a packet (instruction or status) with header, stuffing, length and CRC.
/// For a status packet pass instruction = kStatus and the ERROR byte as params[0].
size_t build_packet(uint8_t id, uint8_t instruction, const uint8_t* params, size_t size,
                    uint8_t* out, size_t capacity) noexcept;
size_t build_ping(uint8_t id, uint8_t* out, size_t capacity) noexcept;
size_t build_reboot(uint8_t id, uint8_t* out, size_t capacity) noexcept;
size_t build_read(uint8_t id, uint16_t address, uint16_t length, uint8_t* out,
                  size_t capacity) noexcept;
size_t build_write(uint8_t id, uint16_t address, const uint8_t* data, size_t size, uint8_t* out,
                   size_t capacity) noexcept;
/// Sync read of `length` bytes at `address` from each of `ids` (broadcast id; each servo
/// answers with its own status packet, in the order of `ids`).
size_t build_sync_read(uint16_t address, uint16_t length, const uint8_t* ids, size_t num_ids,
                       uint8_t* out, size_t capacity) noexcept;
/// Sync write: `data` holds num_ids blocks of `length` bytes, one per id (no reply).
size_t build_sync_write(uint16_t address, uint16_t length, const uint8_t* ids,
                        const uint8_t* data, size_t num_ids, uint8_t* out,
                        size_t capacity) noexcept;
/// Status packet with ERROR byte `error` and `size` bytes of data.
size_t build_status(uint8_t id, uint8_t error, const uint8_t* data, size_t size, uint8_t* out,
                    size_t capacity) noexcept;

/// Little-endian helpers for control-table values.
inline void put_u16(uint8_t* p, uint32_t v) noexcept {
  p[0] = static_cast<uint8_t>(v & 0xFF);
  p[1] = static_cast<uint8_t>((v >> 8) & 0xFF);
}
inline void put_u32(uint8_t* p, uint32_t v) noexcept {
  put_u16(p, v & 0xFFFF);
  put_u16(p + 2, v >> 16);
}
inline uint16_t get_u16(const uint8_t* p) noexcept {
  return static_cast<uint16_t>(p[0] | (p[1] << 8));
}
inline uint32_t get_u32(const uint8_t* p) noexcept {
  return uint32_t{get_u16(p)} | (uint32_t{get_u16(p + 2)} << 16);
}

/// One parsed packet (parameters already unstuffed). For a status packet `error` holds the
/// ERROR byte and `params` the data after it.
struct Packet {
  uint8_t id = 0;
  uint8_t instruction = 0;
  uint8_t error = 0;
  const uint8_t* params = nullptr;
  size_t size = 0;  ///< number of bytes at params
};

/// Incremental parser: feed bytes as they arrive from the wire; it resynchronises on the next
/// header after noise or a bad packet. Fixed internal buffer, no allocation.
class PacketParser {
 public:
  static constexpr size_t kMaxPacket = 1024;

  enum class Event : uint8_t {
    kNone,       ///< need more bytes
    kPacket,     ///< a packet is complete: see packet()
    kCrcError,   ///< a packet arrived with a wrong CRC (dropped)
    kMalformed,  ///< impossible length (dropped)
  };

  /// Feed one byte.
  Event feed(uint8_t byte) noexcept;
  /// The last complete packet; valid until the next feed().
  const Packet& packet() const noexcept { return packet_; }
  /// Forget any partial packet.
  void reset() noexcept { have_ = 0; }

 private:
  uint8_t buf_[kMaxPacket] = {};
  size_t have_ = 0;
  size_t need_ = 0;
  Packet packet_{};
};

}  // namespace gap::drivers::dxl
