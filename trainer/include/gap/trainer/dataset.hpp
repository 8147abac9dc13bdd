#pragma once
/// @file dataset.hpp
/// The gap dataset format (docs/dataset-format.md): a directory of raw little-endian arrays,
/// one file per field, each memory-mappable, plus manifest.json (shapes, cameras, episode
/// index, train/validation split, normalisation statistics, build report). Training and
/// inference read it through Dataset without ever parsing logs again.
///
///   manifest.json                      format "gap-dataset", version 1
///   utime.i64          [N]             obs_utime of each sample (us)
///   state.f32          [N][7]          s_t = p(3), continuous theta(3), gripper
///   ee_quat.f32        [N][4]          current tool orientation, unit quaternion wxyz
///                                      (optional: absent in datasets built before it)
///   action.f32         [N][L][8]       chunk: position(3), quaternion wxyz(4), gripper
///   expert_phase.i32   [N]             expert phase index, -1 where unknown
///   rho.f32            [N]             transition probability (0 until `gap-train phases`)
///   cpd.u8             [N]             1 at CPD change points (0 until `gap-train phases`)
///   camera_<name>.u8   [N][H][W][3]    RGB, one file per camera
///
/// Samples of one episode are contiguous; the manifest's episode table gives start and length.

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gap/trainer/proprio.hpp"

namespace gap::trainer {

inline constexpr int kActionDim = 8;  ///< position 3, quaternion wxyz 4, gripper 1
inline constexpr int kDatasetVersion = 1;

/// One camera stream of a dataset.
struct CameraSpec {
  std::string name;     ///< "wrist", "front"
  std::string channel;  ///< LCM channel it came from
  int width = 0;        ///< [px] stored resolution
  int height = 0;
};

/// One episode's row of the manifest.
struct EpisodeInfo {
  int64_t start = 0;   ///< first sample index
  int64_t length = 0;  ///< number of samples
  std::string task;
  int64_t seed = 0;
  int64_t episode = 0;      ///< episode number from the EPISODE events
  bool success = false;
  std::string placement;
  std::string perturbation;
  std::string source;       ///< log file it came from
  std::string split;        ///< "train" or "val"
  std::vector<std::string> phase_names;  ///< expert phase names by index (may be empty)
};

/// Mean and standard deviation per dimension (std floored at 1e-6).
struct NormStats {
  std::vector<float> mean;
  std::vector<float> std;
};

/// One episode as the writer takes it.
struct EpisodeData {
  EpisodeInfo info;                      ///< start, length and split are filled by the writer
  std::vector<int64_t> utime;            ///< [T]
  std::vector<State7> state;             ///< [T]
  /// [T] current tool orientation (unit, wxyz, the hemisphere the action quaternions were
  /// flipped to). Empty: not recorded (then every episode of the dataset must leave it empty).
  std::vector<std::array<float, 4>> ee_quat;
  std::vector<float> action;             ///< [T * L * 8]
  std::vector<int32_t> expert_phase;     ///< [T]
  std::vector<std::vector<uint8_t>> images;  ///< per camera, [T * H * W * 3]
};

/// Streams episodes into a dataset directory; finish() writes the manifest last, so a
/// directory without a manifest is an unfinished build. Not thread-safe.
class DatasetWriter {
 public:
  /// Creates `dir` (or empties our files in it).
  /// @throws std::runtime_error on I/O errors or a bad layout.
  DatasetWriter(const std::string& dir, std::vector<CameraSpec> cameras, int horizon,
                double val_fraction = 0.1, uint64_t split_seed = 0);
  ~DatasetWriter();
  DatasetWriter(const DatasetWriter&) = delete;
  DatasetWriter& operator=(const DatasetWriter&) = delete;

  /// Appends one episode. @throws std::invalid_argument if its arrays disagree in length,
  /// std::runtime_error on I/O errors.
  void add_episode(const EpisodeData& episode);
  /// Assigns the split (deterministic per task/seed/episode; at least one validation episode
  /// when there are two or more), computes train statistics and writes manifest.json;
  /// `report` (a JSON object as text, may be empty) is stored under "build".
  void finish(const std::string& report_json);
  int64_t num_samples() const noexcept { return samples_; }
  size_t num_episodes() const noexcept { return episodes_.size(); }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::vector<EpisodeInfo> episodes_;
  int64_t samples_ = 0;
};

/// A read-only, memory-mapped dataset. Movable.
class Dataset {
 public:
  /// Opens and validates `dir` (manifest and file sizes).
  /// @throws std::runtime_error with the reason on any mismatch.
  static Dataset open(const std::string& dir);
  Dataset(Dataset&&) noexcept;
  Dataset& operator=(Dataset&&) noexcept;
  ~Dataset();

  int64_t num_samples() const noexcept;
  int horizon() const noexcept;
  const std::vector<CameraSpec>& cameras() const noexcept;
  const std::vector<EpisodeInfo>& episodes() const noexcept;
  const NormStats& state_stats() const noexcept;   ///< over train samples, 7 dims
  const NormStats& delta_stats() const noexcept;   ///< of s_t - s_{t-1} within train episodes
  const NormStats& action_stats() const noexcept;  ///< over train chunks, 8 dims

  const int64_t* utime() const noexcept;        ///< [N]
  const float* state() const noexcept;          ///< [N][7]
  /// [N][4] current tool orientation (wxyz), or nullptr for a dataset built without it.
  const float* ee_quat() const noexcept;
  const float* action() const noexcept;         ///< [N][L][8]
  const int32_t* expert_phase() const noexcept; ///< [N]
  const float* rho() const noexcept;            ///< [N]
  const uint8_t* cpd() const noexcept;          ///< [N]
  /// Camera `c` (index into cameras()), [N][H][W][3].
  const uint8_t* images(size_t c) const noexcept;
  /// The manifest as text (for sections this API does not expose).
  const std::string& manifest_text() const noexcept;
  const std::string& dir() const noexcept;

  /// States of episode `e` as State7 (a copy).
  std::vector<State7> episode_states(size_t e) const;

 private:
  Dataset();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Replaces rho.f32 and cpd.u8 of a dataset (atomically per file) and stores `phases_json`
/// (a JSON object as text: parameters, scores) under "phases" in the manifest.
/// @throws std::runtime_error on size mismatch or I/O errors.
void write_phase_labels(const std::string& dir, const std::vector<float>& rho,
                        const std::vector<uint8_t>& cpd, const std::string& phases_json);

}  // namespace gap::trainer
