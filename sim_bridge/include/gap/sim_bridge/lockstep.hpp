#pragma once
/// @file lockstep.hpp
/// The one lockstep episode loop, shared by demonstration collection (gap-collect) and policy
/// evaluation (gap-eval): gap-sim, a fresh gap-servo and a fresh actor (the scripted expert, or
/// a policy through gap-infer) on one memq:// node in one thread. Each tick steps the simulator
/// 1 ms and delivers its messages, then the actor works, so an episode is deterministic and
/// runs as fast as the CPU allows. Lives in gap::sim_collect, which links gap::controller.
///
///   gap::sim_bridge::LockstepRunner runner(robot, sim_config, servo_config);
///   gap::EpisodeResult plan;  // task, placement, perturbation, episode, placement_seed
///   const auto r = runner.run(plan, gap::sim_bridge::expert_actor({}), {});

#include <functional>
#include <memory>
#include <string>

#include "gap/common/episode.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/sim_bridge/camera.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace gap::sim_bridge {

/// What acts in an episode: publishes POLICY_ACTION on the runner's node. An ActorFactory
/// makes a fresh one for every episode; it is destroyed when the episode ends.
class Actor {
 public:
  virtual ~Actor() = default;
  /// Called after each lockstep tick (for asynchronous work; most actors need nothing).
  virtual void after_tick() {}
  /// POLICY_ACTION chunks published in this episode.
  virtual int64_t chunks() const = 0;
};

using ActorFactory = std::function<std::unique_ptr<Actor>(gap::LcmNode& node)>;

/// The scripted expert (ExpertNode, what gap-expert runs) as an actor.
ActorFactory expert_actor(const ExpertConfig& config);

/// How an episode runs, beyond its plan.
struct EpisodeOptions {
  double time_limit_s = 0.0;  ///< sim time; 0: the task's own limit
  double settle_s = 0.0;      ///< sim time run on after success before EPISODE stop
  std::string log_path;       ///< non-empty: every message of the episode into this LCM log
};

/// The simulator's reset for `plan` (task, placement_seed, placement, perturbation).
/// @throws gap::ConfigError(`source`, field, ...) for an unknown task, placement or perturbation.
ResetRequest reset_request(const gap::EpisodeResult& plan, const std::string& source);

class LockstepRunner {
 public:
  /// `sim` runs with clock = "lockstep" whatever it says. @throws SimError, gap::ConfigError, CameraError
  LockstepRunner(const gap::RobotModel& robot, const SimConfig& sim, const gap::controller::ServoConfig& servo,
                 GlContextFactory gl = {});
  ~LockstepRunner();
  LockstepRunner(const LockstepRunner&) = delete;
  LockstepRunner& operator=(const LockstepRunner&) = delete;

  /// One episode: reset to `plan`'s placement -> messages left from the last episode dropped ->
  /// log opened -> fresh servo and actor -> EPISODE start -> ticks until success (and
  /// settle_s more) or the time limit -> EPISODE stop -> log closed -> actor and servo gone.
  /// Returns `plan` with the outcome filled in (log_file: the log's file name).
  /// @throws gap::ConfigError for a bad plan; std::runtime_error if the log cannot be written.
  gap::EpisodeResult run(const gap::EpisodeResult& plan, const ActorFactory& make_actor,
                         const EpisodeOptions& options = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::sim_bridge
