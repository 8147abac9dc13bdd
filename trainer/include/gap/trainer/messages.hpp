#pragma once
/// @file messages.hpp
/// Decoding of hostile LCM payloads with the generated code: lcm-gen's decode() resizes an
/// array to the count found in the payload before it reads it, so the build bounds every
/// count by the payload's length first (cmake/HardenLcmDecode.cmake); these wrappers add the
/// size limit of decode()'s int length and turn any exception into false.

#include <cstddef>
#include <cstdint>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/expert_phase_t.hpp>
#include <gap/image_t.hpp>

namespace gap::trainer {

/// Decode `size` bytes into `out`; false (out unspecified) on any inconsistency.
bool decode_message(const uint8_t* data, size_t size, gap::arm_state_t* out) noexcept;
bool decode_message(const uint8_t* data, size_t size, gap::image_t* out) noexcept;
bool decode_message(const uint8_t* data, size_t size, gap::action_chunk_t* out) noexcept;
bool decode_message(const uint8_t* data, size_t size, gap::episode_t* out) noexcept;
bool decode_message(const uint8_t* data, size_t size, gap::expert_phase_t* out) noexcept;

/// Reads an image_t's utime (its first field) without copying the pixels; false when the
/// payload is not an image_t (fingerprint) or too short.
bool peek_image_utime(const uint8_t* data, size_t size, int64_t* utime) noexcept;

}  // namespace gap::trainer
