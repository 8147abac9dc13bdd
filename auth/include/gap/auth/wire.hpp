#pragma once
/// @file wire.hpp
/// The authentication trailer's layout (docs/auth.md). A signed message is the LCM-encoded
/// payload followed by this fixed-size trailer; LCM's generated decoders (C++ and Java) read
/// only the bytes their type needs, so stock tools (lcm-spy, lcm-logger, gap-train) still
/// decode the payload and ignore the trailer.
///
///   offset  size  field
///        0     4  magic "GAPA" (the format version)
///        4     4  key id, little endian (which key of the rotation signed it)
///        8    16  sender id, ASCII, NUL padded (at most 15 characters)
///       24     8  counter, little endian: strictly increasing per sender (replay protection)
///       32     8  sender's wall clock [us], little endian (time window)
///       40    32  MAC: keyed BLAKE2b-256 over a domain tag, the channel name, the payload
///                 and bytes 0..39 of this trailer
#include <cstddef>
#include <cstdint>

namespace gap::auth {

inline constexpr size_t kKeyBytes = 32;
inline constexpr size_t kSenderBytes = 16;
inline constexpr size_t kMaxSenderLength = kSenderBytes - 1;
inline constexpr size_t kMacBytes = 32;
inline constexpr size_t kTrailerBytes = 4 + 4 + kSenderBytes + 8 + 8 + kMacBytes;  // 72
inline constexpr size_t kTrailerSignedBytes = kTrailerBytes - kMacBytes;             // 40
inline constexpr char kMagic[4] = {'G', 'A', 'P', 'A'};

}  // namespace gap::auth
