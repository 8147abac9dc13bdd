#pragma once
/// @file collect.hpp
/// Demonstration collection (gap-collect): the scripted expert through the lockstep episode
/// loop (lockstep.hpp: SimNode + a fresh ServoNode + ExpertNode over memq://), writing every
/// channel of each episode into a standard LCM log (lcm::LogFile; readable by lcm-logplayer),
/// with EPISODE start/stop events and DIR/summary.json; or the same against a running stack
/// (live). Lives in gap::sim_collect (links gap::controller), so that gap::sim_bridge itself
/// does not depend on the controller.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/episode.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace gap::sim_bridge {

/// gap-collect's own keys (config/collect.toml, section [collect]).
struct CollectConfig {
  std::string task = "pick_place";  ///< collect.task
  int64_t episodes = 10;            ///< collect.episodes
  std::string out_dir = "demos";    ///< collect.out_dir
  std::string placement = "id";     ///< collect.placement: id | ood
  std::string perturbation;         ///< collect.perturbation
  int64_t seed = 0;                 ///< collect.seed: episode i uses seed + i
  bool write_logs = true;           ///< collect.write_logs: one LCM log per episode
  double settle_s = 0.0;            ///< collect.settle_s: sim time after success before EPISODE stop
  /// collect.dart_std [m]: execution noise of the expert (DART; labels stay clean, on
  /// EXPERT_ACTION). < 0: the task's default (TaskSpec::dart_std); 0: off. Overrides
  /// expert.dart_std.
  double dart_std = -1.0;

  /// Registers every key above.
  void bind(gap::ConfigSchema& schema);
};

/// Episode `index` of a collection run, before it runs (policy "expert", placement seed
/// collect.seed + index): the lockstep and the live collection number episodes through this.
gap::EpisodeResult collection_plan(const CollectConfig& collect, int64_t index);

struct CollectSummary {
  std::vector<gap::EpisodeResult> episodes;  ///< one summary.json entry each
  double success_rate = 0;
  double wall_s = 0;  ///< wall-clock time of the whole run
};

class Collector {
 public:
  /// @throws SimError, gap::ConfigError, CameraError, std::runtime_error (output directory)
  Collector(const gap::RobotModel& robot, const SimConfig& sim, const gap::controller::ServoConfig& servo,
            const ExpertConfig& expert, const CollectConfig& collect, GlContextFactory gl = {});
  ~Collector();
  /// Runs episode `index` of the run (collection_plan(collect, index)): reset -> EPISODE
  /// start -> expert until success (+ settle_s) or the time limit -> EPISODE stop.
  gap::EpisodeResult run_episode(int64_t index);
  /// Runs all configured episodes and writes out_dir/summary.json (and returns it).
  CollectSummary run();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Episodes of a running gap-sim driven over `node` (SIM_CONTROL, SIM_TASK, EPISODE): the
/// part of live collection that gap-eval --live shares.
class LiveEpisodes {
 public:
  /// How long to wait for gap-sim (wall clock), beyond the plan.
  struct Options {
    double time_limit_s = 0.0;        ///< sim time; 0: the task's own limit
    double reset_timeout_s = 10.0;    ///< for gap-sim to answer the reset
    double silence_timeout_s = 10.0;  ///< without SIM_TASK, which ends the episode with an error
  };
  /// Subscribes and advertises on `node`, which must outlive this object.
  explicit LiveEpisodes(gap::LcmNode& node);
  ~LiveEpisodes();
  LiveEpisodes(const LiveEpisodes&) = delete;
  LiveEpisodes& operator=(const LiveEpisodes&) = delete;
  /// Publishes SIM_CONTROL RESET, waits for the new episode's first SIM_TASK, publishes
  /// EPISODE start, waits (wall clock, handling `node`, so the caller's subscriptions on it
  /// are served too) for a SIM_TASK with success or elapsed_s >= the time limit, publishes
  /// EPISODE stop. Ends early (success false) once gap::stop_requested(). `steps` (may be
  /// empty) gives the policy steps for the result and the stop event (default: duration x
  /// 10 Hz); `poll` (may be empty) is called every 50 ms and may throw to abort.
  /// @throws std::runtime_error when gap-sim does not answer the reset or falls silent;
  ///         gap::ConfigError for an unknown task, placement or perturbation.
  /// Returns `plan` (task, placement, perturbation, episode, placement_seed) with the outcome.
  gap::EpisodeResult run(const gap::EpisodeResult& plan, const Options& options,
                         const std::function<int64_t()>& steps = {}, const std::function<void()>& poll = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Live mode: the real processes (gap-sim, gap-servo, gap-expert, e.g. launch/sim.toml) run
/// over `lcm_url`; for each episode this starts `lcm-logger` on DIR/episode_NNNNN.lcmlog,
/// publishes SIM_CONTROL RESET, EPISODE start, waits (wall clock) for SIM_TASK success or the
/// time limit, publishes EPISODE stop, stops the logger; then writes DIR/summary.json.
/// `logger` is the lcm-logger executable ("" = no logs).
/// @throws std::runtime_error when gap-sim does not answer the reset within 10 s.
CollectSummary run_live_collection(const CollectConfig& collect, const std::string& lcm_url,
                                   const std::string& logger = "lcm-logger");

/// summary.json contents for `summary` (also used by tests).
std::string summary_json(const CollectSummary& summary);

}  // namespace gap::sim_bridge
