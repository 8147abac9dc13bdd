#pragma once
/// @file loader.hpp
/// Batches for policy training, assembled from a gap::trainer::Dataset in background
/// threads (torch-free: plain arrays that the trainer wraps without copying).
///
/// A batch's content depends only on (seed, epoch, batch index): the shuffle, the random
/// shifts and the proprioception mask are drawn per global sample position from counters,
/// so the result does not depend on thread scheduling, on the number of loader threads or
/// on how the global batch is split over data-parallel ranks.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer_policy/config.hpp"

namespace gap::trainer_policy {

/// One (local) batch. Layouts are row-major.
struct HostBatch {
  int size = 0;                 ///< B, samples on this rank
  int64_t batch_index = 0;      ///< within the epoch
  std::vector<uint8_t> images;  ///< [B][H][C][h][w][3] RGB at the network input size
  std::vector<float> state;     ///< [B][H][7] normalised
  std::vector<float> action;    ///< [B][L][8] normalised targets in the model's action frame
  std::vector<float> rho;       ///< [B] transition probability of the current step (LoaderSpec::rho)
  std::vector<float> ref_rho;   ///< [B] the diagnostics' reference rho (LoaderSpec::ref_rho)
  std::vector<float> keep;      ///< [B] 1 = proprioception kept, 0 = masked (method mask)
  std::vector<int64_t> index;   ///< [B] dataset sample indices
  double global_rho_mean = 0.0; ///< mean rho over the global batch (all ranks)
  double global_ref_hi = 0.0;   ///< fraction of the global batch with ref_rho > 0.5
};

/// What a loader produces.
struct LoaderSpec {
  ModelConfig model;        ///< history, horizon, cameras, sizes, action frame, normalisation
  int shift = 0;            ///< random shift augmentation [px]; 0 = off
  bool mask = false;        ///< draw `keep` with P(drop) = model.mask_prob
  int global_batch = 64;
  int world_size = 1, rank = 0;
  uint64_t seed = 0;
  bool shuffle = true;
  bool drop_last = true;    ///< false: a last, smaller batch (validation; world_size 1 only)
  int threads = 2;          ///< background workers (0: assemble in next())
  int prefetch = 4;         ///< batches assembled ahead
  int64_t max_batches = 0;  ///< per epoch; 0 = all
  /// rho of every dataset sample [N] that batches carry (HostBatch::rho, global_rho_mean):
  /// GAP's source (gap_rho_values); null: the dataset's rho.f32.
  std::shared_ptr<const std::vector<float>> rho;
  /// The reference rho [N] by which diagnostics split samples into transitions (> 0.5) and
  /// the rest (HostBatch::ref_rho, global_ref_hi); null: the dataset's rho.f32.
  std::shared_ptr<const std::vector<float>> ref_rho;
};

/// The expert-phase transition indicator [N]: 1 for a sample within `window` ticks of a
/// change of expert phase in its episode (|t - k| <= window, k the first tick of the new
/// phase, both phases known: trainer::expert_switches), else 0. All zeros where the dataset
/// has no expert phases (expert_phase.i32 all -1).
std::vector<float> expert_transition_rho(const trainer::Dataset& ds, int window);
/// GAP's rho of every sample [N] from the source `g.rho`: the dataset's rho.f32 (lstm), the
/// expert indicator with `g.expert_window` (expert), or `g.rho_value` everywhere (constant).
std::vector<float> gap_rho_values(const trainer::Dataset& ds, const GapOptions& g);
/// Whether any sample of `ds` has a known expert phase (>= 0) next to a change of phase.
bool has_expert_switches(const trainer::Dataset& ds);

/// Sample indices of the episodes whose split is `split` ("train" or "val"), in order.
std::vector<int64_t> split_indices(const trainer::Dataset& ds, const std::string& split);

/// Fills the normalisation (state, action in the configured frame) and the reference
/// quaternion of `c` from the samples `train` of `ds`; also cameras, horizon and the
/// dataset resolution. @throws std::runtime_error if `train` is empty.
void fit_data_config(const trainer::Dataset& ds, const std::vector<int64_t>& train, ModelConfig& c);

/// Whether a trained model can read `ds`: the same cameras (names, order), one resolution for
/// all of them (any: frames are resized), the same chunk length, and ee_quat for the action
/// frame relative_pose. @throws std::runtime_error naming the dataset and what differs.
void check_dataset_matches(const trainer::Dataset& ds, const ModelConfig& c);

/// Maps one raw action chunk [L][8] (absolute targets) observed at state `s` (7) and tool
/// orientation `q` (w, x, y, z; read only by ActionFrame::kRelativePose, may be null
/// otherwise) to the normalised network target [L][8]; `to_action` is its inverse
/// (quaternion re-normalised).
void to_target(const float* chunk, const float* s, const float* q, const ModelConfig& c, float* out) noexcept;
void to_action(const float* target, const float* s, const float* q, const ModelConfig& c, float* out) noexcept;
/// Normalises one state (7 values) with the config's statistics.
void normalize_state(const float* s, const ModelConfig& c, float* out) noexcept;

/// Resizes one RGB frame (area interpolation; a copy when the sizes agree).
void resize_rgb(const uint8_t* src, int src_h, int src_w, uint8_t* dst, int dst_h, int dst_w);

/// Background batch assembly over a fixed list of sample indices. One consumer thread.
class BatchLoader {
 public:
  /// `ds` must outlive the loader. Frames are resized to the network input once, here.
  /// @throws std::invalid_argument if the global batch does not split over the ranks.
  BatchLoader(const trainer::Dataset& ds, std::vector<int64_t> indices, LoaderSpec spec);
  ~BatchLoader();
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;

  /// Batches that one epoch yields.
  int64_t batches_per_epoch() const noexcept;
  /// Number of samples in the index list.
  int64_t num_samples() const noexcept;
  /// Starts assembling epoch `epoch` (stops any epoch in progress).
  void start_epoch(int epoch);
  /// The next batch of the current epoch, in order; false at its end.
  bool next(HostBatch& out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::trainer_policy
