#pragma once
/// @file frame_cache_stats.hpp
/// Counters of a policy's frame cache (Policy::frame_cache_stats(), docs/inference.md "Frame
/// cache"). Torch-free, so gap-infer's backend interface reports the same struct
/// (gap::inference::BackendStats) without including the policy library.

#include <cstdint>

namespace gap::trainer {

struct FrameCacheStats {
  int64_t acts = 0;
  int64_t encoder_calls = 0;   ///< image-encoder invocations (a batch of C frames each with frame ids)
  int64_t frames_encoded = 0;  ///< frames resized and encoded
  int64_t frames_reused = 0;   ///< frames whose token came from the cache
  int64_t id_conflicts = 0;    ///< cached ids whose frames differed from the new ones (encoded again)
  int64_t cached_frames = 0;   ///< tokens held now (at most H x C)
};

}  // namespace gap::trainer
