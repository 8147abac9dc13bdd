#pragma once
/// @file reliance.hpp
/// Modality reliance of a trained policy (`gap-eval reliance`): how far its predicted action
/// chunk follows the camera images versus the proprioceptive state, offline, on a dataset.
/// For ordered pairs of episodes (A, B) and every sample index t of A (t < min(len A, len B)):
///   - natural:        A's states + A's frames -> chunk; error vs A's label chunk;
///   - camera swap:    A's states + B's frames at the same indices -> where does the chunk go:
///                     to A's label (follows the state) or to B's (follows the image)?
///   - tool_down:      A's frames, A's states with theta replaced by the theta of the exact
///                     tool-down orientation (gap::trainer::ProprioTracker) -> how far it moves;
///   - position_noise: A's frames, Gaussian noise on the history's positions -> how far it moves.
/// Every number is grouped by phase (rho > 0.5 'transition' / 'steady' when the dataset has
/// phase labels; the expert phase) with count, median and mean. Torch-free header; the
/// implementation (gap::trainer_policy::Policy) lives in gap::inference_torch.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace gap::inference {

struct RelianceOptions {
  std::string policy;              ///< checkpoint (gap-train policy)
  std::string data;                ///< dataset with the policy's cameras and horizon
  int pairs = 8;                   ///< ordered episode pairs (A, B), A != B, drawn with `seed`
  /// Explicit pairs (episode indices of the dataset's table; A == B allowed): replaces `pairs`.
  std::vector<std::pair<int, int>> explicit_pairs;
  int64_t max_samples = 0;         ///< > 0: at most this many (pair, t) samples, drawn with `seed`
  uint64_t seed = 0;
  double noise_m = 0.01;           ///< position_noise: std per axis [m]
  /// follows_image is undefined where A's and B's labels are closer than this [mm].
  double min_separation_mm = 10.0;
  int threads = 2;                 ///< torch intra-op threads
  std::string device = "cpu";
};

/// Where a swapped-image prediction's step lies between the two episodes' labels.
struct SwapStep {
  double to_state_mm = 0.0, to_image_mm = 0.0;        ///< xyz distance to A's / B's label
  double to_state_xy_mm = 0.0, to_image_xy_mm = 0.0;  ///< the same in the xy plane
  double separation_mm = 0.0;                         ///< |label A - label B| (xyz)
  /// d(A) / (d(A) + d(B)): 1 follows the image's episode, 0 the state's; nullopt when the
  /// labels are closer than min_separation_mm (e.g. B = A).
  std::optional<double> follows_image, follows_image_xy;
  /// The same with B's label in the policy's action frame: for a relative frame B's motion
  /// label_B - p_B(t) started at A's position p_A(t) (the network predicts offsets from the
  /// state's position, so the absolute score leans to the state even for a vision-only policy);
  /// equal to the absolute one for an absolute frame.
  double to_image_frame_mm = 0.0, separation_frame_mm = 0.0;
  std::optional<double> follows_image_frame;
};

/// One (pair, t) sample. Distances in mm; "mean" = over the chunk's L steps.
struct RelianceSample {
  int pair = 0;                    ///< index into RelianceResult::pairs
  int episode_a = 0, episode_b = 0;
  int64_t t = 0;                   ///< index within A (and B)
  float rho = 0.f;                 ///< A's rho at t
  int expert_phase = -1;           ///< A's expert phase at t
  double natural_mean_mm = 0.0, natural_first_mm = 0.0, natural_last_mm = 0.0;
  SwapStep swap_first, swap_last;
  double swap_move_mm = 0.0;       ///< mean change of the chunk by the swap
  /// State perturbations: mean change of the chunk in the policy's action frame (see
  /// docs/inference.md), and that over natural_mean_mm (nullopt if the natural error is 0).
  double tool_down_move_mm = 0.0, position_noise_move_mm = 0.0;
  std::optional<double> tool_down_ratio, position_noise_ratio;
};

/// Count, median and mean of one metric's defined values (median/mean nullopt when none).
struct MetricSummary {
  int64_t count = 0;
  int64_t undefined = 0;
  std::optional<double> median, mean;
};

/// One group of samples: "all", "transition", "steady", or an expert phase.
struct RelianceGroup {
  std::string kind;                ///< "all" | "rho" | "expert_phase"
  std::string key;                 ///< "all", "transition", "steady", or the phase index
  std::string name;                ///< display name (the phase's name when known)
  int64_t samples = 0;
  std::map<std::string, MetricSummary> metrics;  ///< by metric name (reliance_metric_names())
};

struct RelianceResult {
  RelianceOptions options;
  std::string policy_method, policy_fusion, action_frame, preset;
  int history = 0, horizon = 0;
  std::vector<std::string> cameras;
  std::string pair_source;         ///< "val", "all" or "explicit"
  bool phase_labels = false;       ///< the dataset has rho from `gap-train phases`
  std::vector<std::pair<int, int>> pairs;
  std::vector<std::string> phase_names;  ///< by expert phase index ("" when unknown)
  std::vector<RelianceSample> samples;
  std::vector<RelianceGroup> groups;     ///< all, then transition/steady, then expert phases
  double seconds = 0.0;
};

/// The metric names of RelianceGroup::metrics, in table order.
const std::vector<std::string>& reliance_metric_names();

/// Runs the diagnostic. `log` (may be null) receives progress lines.
/// @throws std::runtime_error (unreadable checkpoint or dataset, a dataset with other
///         cameras or horizon, no samples), std::invalid_argument (bad options).
RelianceResult run_reliance(const RelianceOptions& options, void (*log)(const char* line) = nullptr);

/// Groups samples (all, rho when `phase_labels`, expert phases) with their summaries.
std::vector<RelianceGroup> group_reliance(const std::vector<RelianceSample>& samples, bool phase_labels,
                                          const std::vector<std::string>& phase_names);

/// reliance.json: options, the policy's method / fusion / action frame, dataset, pairs,
/// groups (per metric count, undefined, median, mean; null where undefined) and samples.
std::string reliance_json(const RelianceResult& result);
/// A small Markdown table: one row per group.
std::string reliance_table(const RelianceResult& result);
/// One line for stdout.
std::string reliance_summary(const RelianceResult& result, const std::string& out_dir);
/// Writes DIR/reliance.json and DIR/reliance.md atomically (temporary file + rename).
/// @throws std::runtime_error on I/O errors.
void write_reliance(const RelianceResult& result, const std::string& dir);

}  // namespace gap::inference
