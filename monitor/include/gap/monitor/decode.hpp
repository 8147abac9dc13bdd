#pragma once
/// @file decode.hpp
/// Decode any gap lcmtype by its fingerprint (the first 8 bytes of every LCM message) into
/// JSON, for gap-echo, gap-top and scripts. Messages are hostile: a truncated or foreign
/// payload is a status, never a crash.

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace gap::monitor {

enum class DecodeStatus {
  kOk,           ///< decoded; the JSON holds every field
  kUnknownType,  ///< fingerprint of none of our types (or shorter than 8 bytes)
  kFailed,       ///< our fingerprint, but the payload does not decode (truncated, corrupt)
};

/// Our type name ("arm_state_t") for a payload's fingerprint; nullptr if it is none of ours.
const char* type_name_of(const void* data, int size) noexcept;

/// Every type this decoder knows ("action_chunk_t", ...).
std::vector<std::string> known_type_names();

/// The fingerprint (big-endian first 8 bytes) as 16 hex digits; "" if shorter than 8 bytes.
std::string fingerprint_hex(const void* data, int size);

/// The message's seq field without a full decode: every gap type starts with
/// int64 utime, int64 seq after the fingerprint. False for foreign or short payloads.
bool peek_seq(const void* data, int size, int64_t* seq) noexcept;

/// Whether the payload decodes as the type its fingerprint names (no JSON: cheap enough for
/// every message of a 1 kHz channel).
DecodeStatus check_decode(const void* data, int size);

/// Decode into `out` (an object with the message's fields). Byte arrays
/// (image_t.data) are summarised as their length, not dumped.
DecodeStatus decode_to_json(const void* data, int size, nlohmann::json* out);

/// Readable multi-line text of a decoded message ("field: value" per line, arrays inline,
/// doubles with 6 significant digits), for gap-echo --text.
std::string json_to_text(const nlohmann::json& message, int indent = 0);

}  // namespace gap::monitor
