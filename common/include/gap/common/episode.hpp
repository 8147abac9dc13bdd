#pragma once
/// @file episode.hpp
/// One episode of a task: a demonstration being collected (gap-collect) or a rollout being
/// evaluated (gap-eval), in lockstep or live. One record for all four, so summary.json,
/// results.json and the EPISODE events are filled from the same fields.

#include <gap/episode_t.hpp>

#include <cstdint>
#include <string>

namespace gap {

struct EpisodeResult {
  // The plan: what is run.
  std::string policy;          ///< who acts: a policy's label, or "expert"
  std::string task;
  std::string placement;       ///< "id" | "ood"
  std::string perturbation;    ///< "" or the visual perturbation
  int64_t seed = 0;            ///< evaluation seed (one set of placements); 0 in collection
  int64_t episode = 0;         ///< EPISODE.episode: index within the seed (collection: within the run)
  int64_t placement_seed = 0;  ///< the simulator's reset seed (EPISODE.seed)
  // The outcome.
  bool success = false;
  double duration_s = 0.0;     ///< sim time from EPISODE start to success or the time limit
  int64_t steps = 0;           ///< policy steps (POLICY_ACTION chunks, 10 Hz)
  int64_t ticks = 0;           ///< 1 kHz sim ticks (lockstep only)
  std::string log_file;        ///< the episode's LCM log (file name), "" when none
};

/// The EPISODE message for `r` at `utime`: episode_t::EVENT_START with the plan, or
/// EVENT_STOP with the outcome as well.
gap::episode_t episode_event(const EpisodeResult& r, int8_t event, int64_t utime);

}  // namespace gap
