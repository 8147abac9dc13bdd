#pragma once
/// @file policy.hpp
/// A trained policy loaded from its checkpoint, for gap-infer and evaluation. Torch-free
/// header (pimpl); linking gap::trainer_policy brings libtorch.

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "gap/trainer/frame_cache_stats.hpp"
#include "gap/trainer/phase_model.hpp"
#include "gap/trainer_policy/config.hpp"

namespace gap::trainer {
class Dataset;
}

namespace gap::trainer_policy {

/// Per-sample outputs of the frozen network's chunks, for linear probing (gap-eval probe).
/// Row-major float arrays, one row per requested sample, in the order requested.
struct Features {
  int64_t samples = 0;
  int vision_dim = 0;          ///< d: width of z_v
  int proprio_dim = 0;         ///< d, or 0 for method vision (no proprioception chunk)
  int target_dim = 0;          ///< L x 8
  std::vector<float> vision;   ///< [N][vision_dim] z_v: the vision chunk's output, as it enters the fusion
  std::vector<float> proprio;  ///< [N][proprio_dim] z_s: the proprioception chunk's output (before any mask)
  std::vector<float> target;   ///< [N][target_dim] normalised targets, exactly what training regresses
  std::vector<float> prediction;  ///< [N][target_dim] the network's own (normalised) prediction
};

/// The last H observations, oldest first. Fewer than H are padded by repeating the oldest
/// (as training does at the start of an episode).
struct Observation {
  /// Proprioceptive states s = p(3), continuous theta(3), gripper (gap::trainer::ProprioTracker).
  std::vector<std::array<float, 7>> states;
  /// Per camera (in Policy::config().cameras order), one RGB frame [height][width][3] per
  /// state, at any resolution (resized to the network's input).
  std::vector<std::vector<std::vector<uint8_t>>> images;
  int width = 0, height = 0;  ///< [px] of the frames in `images`
  /// Current tool orientation (w, x, y, z) at the newest state: the reference of a policy
  /// trained with action frame relative_pose (others ignore it).
  std::array<float, 4> orientation{1.f, 0.f, 0.f, 0.f};
  /// Optional, shaped like `images` (per camera, one per state): an id that identifies the
  /// frame, such as gap-infer's per-message sequence number (0 = unknown). Given, act()
  /// encodes the history observation by observation (the C frames of one state per encoder
  /// call) and, with the frame cache on, reuses the tokens of an observation it encoded in
  /// an earlier act(). Empty: act() encodes all H x C frames in one batch, as training does.
  std::vector<std::vector<uint64_t>> frame_ids;
};

/// Counters of act()'s image encoding (Policy::frame_cache_stats), since load.
using gap::trainer::FrameCacheStats;

/// One action chunk: L rows of position(3), quaternion wxyz(4), gripper(1), absolute.
struct ActionChunk {
  int horizon = 0;
  std::vector<float> actions;  ///< [L][8]
};

/// A policy ready to act. Not thread-safe (one act() at a time). Movable.
class Policy {
 public:
  /// Loads a `gap-train policy` checkpoint; `threads` > 0 sets torch's intra-op threads.
  /// @throws std::runtime_error if the file is missing or not a policy checkpoint.
  static Policy load(const std::string& path, const std::string& device = "cpu", int threads = 0);
  Policy(Policy&&) noexcept;
  Policy& operator=(Policy&&) noexcept;
  ~Policy();

  /// Predicts the action chunk for `obs`. @throws std::invalid_argument if the observation
  /// does not match the configuration (cameras, sizes, empty history, frame_ids' shape).
  ActionChunk act(const Observation& obs);
  /// The per-observation token cache of act() with frame ids (default on). A token set is
  /// reused when all C ids of an observation are known and equal to an observation of the
  /// previous act() and its frames are byte-equal to the stored ones; only the previous
  /// history's observations are kept (at most H). The chunk is bit-identical either way:
  /// off, every history step is encoded again in the same shape (C frames per call).
  /// Turning it off, or clear_frame_cache(), drops the stored tokens; a new load starts empty.
  void set_frame_cache(bool on);
  bool frame_cache() const noexcept;
  void clear_frame_cache();
  FrameCacheStats frame_cache_stats() const noexcept;
  /// The network's configuration (presets, cameras, H, L, normalisation).
  const ModelConfig& config() const noexcept;
  /// Features of samples `indices` of `ds` (no augmentation, eval mode, no gradient; the
  /// weights are not touched), in batches of `batch`. The dataset must have the model's
  /// cameras (same names, same order) and horizon; any resolution (frames are resized).
  /// The first batch is checked against the network's own forward pass (z_v and z_s fused
  /// through the head must reproduce its prediction).
  /// @throws std::runtime_error on a mismatching dataset or a failed check;
  ///         std::out_of_range for an index outside the dataset.
  Features features(const trainer::Dataset& ds, const std::vector<int64_t>& indices, int batch = 64);
  /// A digest (FNV-1a) of every parameter and buffer: equal digests, equal weights.
  uint64_t weights_digest() const;
  /// The dataset's "phases" section (CPD / rho model parameters) as JSON text ("{}" if none).
  const std::string& phases_json() const noexcept;
  /// Bytes of the phase model file stored at training time (empty if none).
  const std::string& phase_model() const noexcept;
  /// The stored phase model, ready for online rho (nullopt if the checkpoint has none).
  /// @throws std::runtime_error if the stored bytes are not a valid phase model.
  std::optional<trainer::PhaseModel> load_phase_model() const;

 private:
  Policy();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::trainer_policy
