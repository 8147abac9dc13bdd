#pragma once
/// @file evaluator.hpp
/// gap-eval's rollouts: an actor (a trained policy through InferNode, or the scripted expert)
/// through the lockstep episode loop that collection uses too (gap/sim_bridge/lockstep.hpp:
/// gap-sim + gap-servo + the actor in one process over memq://), so evaluation is
/// deterministic and as fast as the CPU allows, inference included (synchronous mode:
/// simulated time stands still while the policy thinks).
///
/// Rollout (seed s, episode e) resets the simulator with placement seed
/// seed_base + 1000 s + e, so every policy meets the same placements (a paired comparison).

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/lcm_node.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/inference/eval_report.hpp"
#include "gap/inference/infer_node.hpp"
#include "gap/sim_bridge/camera.hpp"
#include "gap/sim_bridge/lockstep.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace gap::inference {

/// An actor publishes POLICY_ACTION on the evaluator's node; one is created for every rollout.
using gap::sim_bridge::Actor;
using gap::sim_bridge::ActorFactory;

/// The scripted expert as an actor (a reference row in the tables), without execution noise.
ActorFactory expert_actor();
/// A policy through InferNode in synchronous mode; `policy` (and `phase`, may be null) are
/// shared by all rollouts and must outlive the factory's actors.
ActorFactory policy_actor(PolicyBackend* policy, PhaseEstimator* phase, InferConfig config);

/// The paper's intervention experiment: `base` acts, except that during policy steps
/// [window_start, window_start + window_length) the chunks of `other` are executed instead.
/// Both policies see every observation. Models must outlive the actors.
ActorFactory intervention_actor(PolicyBackend* base, PhaseEstimator* base_phase, PolicyBackend* other,
                                PhaseEstimator* other_phase, InferConfig config, int window_start,
                                int window_length);

struct EvalPlan {
  std::string task = "pick_place";
  int episodes = 10;                ///< rollouts per seed
  int seeds = 1;                    ///< evaluation seeds
  int64_t seed_base = 100000;       ///< placement seeds: seed_base + 1000 s + e
  std::string placement = "id";     ///< "id" | "ood"
  std::string perturbation;         ///< "", "table-color", "object-color", "lighting"
  double time_limit_s = 0.0;        ///< 0: the task's own limit
  /// Non-empty: one LCM log per rollout in this directory (every message on the bus, stamped
  /// with sim time; EPISODE start/stop inside), named <label>_<placement>_s<seed>_e<episode>.lcmlog.
  std::string record_dir;
};

/// Rollout `episode` of evaluation seed `seed` under `plan`, before it runs: policy label, task,
/// placement, perturbation, seeds (placement seed seed_base + 1000 seed + episode). The lockstep
/// and the live evaluator number their rollouts through this, so their results line up.
RolloutResult planned_rollout(const EvalPlan& plan, const std::string& label, int seed, int episode);

class Evaluator {
 public:
  /// @throws gap::sim_bridge::SimError, gap::ConfigError, gap::sim_bridge::CameraError
  Evaluator(const gap::RobotModel& robot, const gap::sim_bridge::SimConfig& sim, const gap::controller::ServoConfig& servo,
            gap::sim_bridge::GlContextFactory gl);
  ~Evaluator();
  Evaluator(const Evaluator&) = delete;
  Evaluator& operator=(const Evaluator&) = delete;

  /// Runs every rollout of `plan` with actors from `make_actor`; `on_rollout` sees each result
  /// as it finishes. @throws gap::ConfigError for an unknown task, placement or perturbation.
  std::vector<RolloutResult> run(const std::string& label, const ActorFactory& make_actor, const EvalPlan& plan,
                                 const std::function<void(const RolloutResult&)>& on_rollout = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::inference
