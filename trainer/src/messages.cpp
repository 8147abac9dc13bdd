#include "gap/trainer/messages.hpp"

#include <cstring>
#include <exception>

namespace gap::trainer {
namespace {

// The generated decode, bounded by cmake/HardenLcmDecode.cmake (every array count is checked
// against the payload's length before the resize), with the exceptions a vector's growth can
// still throw turned into false.
template <class T>
bool decode_generated(const uint8_t* data, size_t size, T* out) noexcept {
  if (size > 0x7fffffff) return false;
  try {
    return out->decode(data, 0, static_cast<int>(size)) >= 0;
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace

bool decode_message(const uint8_t* data, size_t size, gap::arm_state_t* out) noexcept {
  return decode_generated(data, size, out);
}
bool decode_message(const uint8_t* data, size_t size, gap::image_t* out) noexcept {
  return decode_generated(data, size, out);
}
bool decode_message(const uint8_t* data, size_t size, gap::action_chunk_t* out) noexcept {
  return decode_generated(data, size, out);
}
bool decode_message(const uint8_t* data, size_t size, gap::episode_t* out) noexcept {
  return decode_generated(data, size, out);
}
bool decode_message(const uint8_t* data, size_t size, gap::expert_phase_t* out) noexcept {
  return decode_generated(data, size, out);
}

bool peek_image_utime(const uint8_t* data, size_t size, int64_t* utime) noexcept {
  // The fingerprint and the first field through the generated primitive decoders, so that a
  // reordered image_t fails test_trainer_dataset's decode_message case, not reads wrong bytes.
  if (size < 16 || size > 0x7fffffff) return false;
  int64_t hash = 0;
  if (__int64_t_decode_array(data, 0, static_cast<int>(size), &hash, 1) < 0 || hash != gap::image_t::getHash())
    return false;
  return __int64_t_decode_array(data, 8, static_cast<int>(size) - 8, utime, 1) >= 0;
}

}  // namespace gap::trainer
