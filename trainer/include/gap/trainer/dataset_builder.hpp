#pragma once
/// @file dataset_builder.hpp
/// `gap-train dataset`: LCM logs -> episodes -> samples aligned to the policy ticks -> dataset.
///
/// Alignment, for each label chunk inside an episode (EXPERT_ACTION when the episode has it,
/// i.e. it was collected with execution noise, else POLICY_ACTION): the ARM_STATE whose
/// utime equals the chunk's obs_utime (else the latest one before it, counted as inexact),
/// and for each camera the newest frame with utime <= obs_utime received (in log order)
/// before that ARM_STATE, as gap-infer forms its observation; EXPERT_PHASE: the latest one
/// with utime <= obs_utime (-1 if none). Episodes come from EPISODE events (start / stop,
/// discard, a relabel after the stop; docs/dataset-format.md, "Episodes"); hostile input is
/// skipped with a counted reason (BuildReport).
///
/// The dataset is built in a sibling temporary directory and renamed to its name at the end:
/// a failed build leaves no directory, a successful one replaces an older dataset there.

#include <cstdint>
#include <functional>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "gap/trainer/dataset.hpp"

namespace gap::trainer {

/// Options of a build.
struct BuildOptions {
  bool keep_unsuccessful = false;  ///< --all: keep failed episodes too
  /// Cameras to store: name and channel. Every kept episode must have frames of each.
  std::vector<std::pair<std::string, std::string>> cameras = {{"wrist", "CAMERA_WRIST"},
                                                               {"front", "CAMERA_FRONT"}};
  int image_width = 96;    ///< [px] stored resolution (frames are resized, INTER_AREA)
  int image_height = 96;
  int horizon = 0;         ///< chunk length L; 0: take it from the first chunk
  std::string source_prefix;  ///< only POLICY_ACTION whose source starts with this ("" = all)
  double val_fraction = 0.1;
  uint64_t split_seed = 0;
};

/// Counts of everything a build met; `skipped` maps a reason to a count of episodes,
/// `events` a reason to a count of events / samples dropped inside kept episodes.
struct BuildReport {
  uint64_t files = 0, files_unreadable = 0, files_not_lcm = 0;
  uint64_t bytes = 0, events = 0;
  uint64_t corrupt_regions = 0, bytes_skipped = 0, truncated_files = 0;
  /// Events per kind (every file): what a recording without episodes did hold.
  uint64_t episode_events = 0, arm_states = 0, frames = 0, policy_actions = 0;
  uint64_t episodes_seen = 0, episodes_kept = 0;
  /// Stopped episodes whose success label an EVENT_RELABEL changed.
  uint64_t episodes_relabelled = 0;
  /// Kept episodes labelled from EXPERT_ACTION (collected with execution noise) instead of
  /// POLICY_ACTION.
  uint64_t episodes_with_expert_labels = 0;
  uint64_t samples = 0;
  double duration_s = 0.0;  ///< sum of kept episodes' duration (first to last sample)
  std::map<std::string, uint64_t> skipped;  ///< episodes skipped, by reason
  std::map<std::string, uint64_t> dropped;  ///< events / samples dropped, by reason
  std::vector<std::string> cameras;
  /// As a JSON object (text).
  std::string to_json() const;
  /// As a few human-readable lines.
  std::string to_text() const;
};

/// No episode survived the build (no EPISODE events at all, or every episode skipped): the
/// message says which and how to record episode markers; nothing was written.
class NoEpisodeError : public std::runtime_error {
 public:
  NoEpisodeError(const std::string& what, BuildReport r) : std::runtime_error(what), report(std::move(r)) {}
  BuildReport report;
};

/// Progress callback: bytes done, bytes total, events so far.
using ProgressFn = std::function<void(uint64_t done, uint64_t total, uint64_t events)>;

/// Expands files and directories (recursively, sorted, regular files only).
std::vector<std::string> expand_log_paths(const std::vector<std::string>& paths);

/// Builds the dataset `out_dir` from `log_files` (in the given order). An existing `out_dir`
/// is replaced if it is a dataset (it has a manifest.json), empty, or an unfinished build.
/// @throws NoEpisodeError when no episode survives; std::runtime_error for output errors or
/// an `out_dir` that is something else.
BuildReport build_dataset(const std::vector<std::string>& log_files, const std::string& out_dir,
                          const BuildOptions& options, const ProgressFn& progress = {});

}  // namespace gap::trainer
