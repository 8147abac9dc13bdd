#pragma once
/// @file expert.hpp
/// Scripted demonstrators for the five tasks (like Meta-World's hard-coded policies) and
/// ExpertNode, gap-expert as a library class.
///
/// The expert reads privileged task state (SIM_TASK) and ARM_STATE, walks through its
/// task's phases (locate, approach, grasp, transport, place/insert: TaskSpec::phases) as a
/// list of tool-centre-point waypoints, and publishes exactly what a trained policy would:
/// POLICY_ACTION chunks (KIND_EE_ABSOLUTE, L steps at dt, stamped with the ARM_STATE utime
/// it used) through gap-servo, plus its phase on EXPERT_PHASE. It plans once per SIM_TASK
/// message (10 Hz of sim time), using the ARM_STATE of the same tick.

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/expert_phase_t.hpp>
#include <gap/sim_task_t.hpp>

#include <Eigen/Core>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/lcm_node.hpp"

namespace gap::sim_bridge {

/// gap-expert's configuration (config/expert.toml).
struct ExpertConfig {
  int horizon = 9;                ///< expert.horizon: chunk length L (the paper's 9)
  double dt = 0.1;                ///< expert.dt [s] between chunk steps
  double speed = 0.25;            ///< expert.speed [m/s] reference speed in free space
  double slow_speed = 0.08;       ///< expert.slow_speed [m/s] near contact (approach, insert)
  double yaw_speed = 1.5;         ///< expert.yaw_speed [rad/s]
  double acceleration = 0.6;      ///< expert.acceleration [m/s^2] easing in and out of waypoints
  double yaw_acceleration = 6.0;  ///< expert.yaw_acceleration [rad/s^2]
  double position_tolerance = 0.006;  ///< expert.position_tolerance [m] waypoint reached
  double noise_std = 0.0;         ///< expert.noise_std [m] random offsets of free-space waypoints
  /// expert.dart_std [m]: DART-style execution noise. > 0: the chunk that drives the arm
  /// (POLICY_ACTION) is the clean chunk shifted by a smooth random offset (an
  /// Ornstein-Uhlenbeck process, this std in x and y, half of it in z) during free-space
  /// motion, decaying before every precise waypoint; the clean chunk, planned from the
  /// perturbed state, goes to EXPERT_ACTION and is the dataset's label. 0: off.
  double dart_std = 0.0;
  double dart_tau = 0.5;          ///< expert.dart_tau [s]: correlation time of the offset
  /// expert.time_consistent: chunks run on through the following waypoints (true), or hold
  /// at the current one as before 2026-12-18 (false; kept for the ablation in RESULTS.md).
  bool time_consistent = true;
  int64_t noise_seed = 0;         ///< expert.noise_seed: mixed with the episode seed
  std::string source = "expert";  ///< expert.source: POLICY_ACTION.source prefix

  /// Registers every key above.
  void bind(gap::ConfigSchema& schema);
};

/// One planning output.
struct ExpertPlan {
  int phase_index = 0;
  std::string phase_name;
  bool finished = false;  ///< all waypoints done (the chunk holds the last pose)
  /// The current waypoint is a pass-through one in free space (tolerance >= 1 cm): execution
  /// noise is allowed (DART); near contact and before precise waypoints it is not.
  bool free_space = false;
};

/// The task scripts, without LCM. Deterministic given the observations and the seed.
class ScriptedExpert {
 public:
  explicit ScriptedExpert(const ExpertConfig& config);
  /// Start an episode of `task` (from SIM_TASK.task); the next plan() re-reads the scene.
  /// @return false for an unknown task.
  bool start(const std::string& task, uint64_t seed);
  /// Fill `chunk` (positions, orientations, gripper, horizon, dt, kind; not utime/seq/session)
  /// from the current state and task observation.
  ExpertPlan plan(const gap::arm_state_t& state, const gap::sim_task_t& task, gap::action_chunk_t* chunk);
  const std::string& task() const noexcept { return task_; }

 private:
  struct Waypoint {
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    double yaw = 0;
    double gripper = 1;
    double wait_s = 0;     // hold this long once reached (gripper motions)
    bool slow = false;     // slow_speed instead of speed
    int phase = 0;
    double tolerance = 0;  // 0: config tolerance
  };
  void build(const gap::arm_state_t& state, const gap::sim_task_t& task);
  void build_after_grasp(const gap::arm_state_t& state, const gap::sim_task_t& task);
  bool object(const gap::sim_task_t& task, const char* name, Eigen::Vector3d* p, double* yaw) const;
  Eigen::Vector3d jitter();

  ExpertConfig config_;
  std::string task_;
  uint64_t seed_ = 0;
  std::mt19937_64 rng_;
  std::vector<Waypoint> waypoints_;
  size_t current_ = 0;
  bool built_ = false;
  bool post_grasp_built_ = false;
  size_t grasp_end_ = 0;  // index of the first waypoint after the grasp
  double waited_s_ = 0;
  Eigen::Vector3d ref_p_ = Eigen::Vector3d::Zero();
  double ref_yaw_ = 0;
  double ref_g_ = 1;
  double ref_speed_ = 0;     // reference speed along the current segment [m/s]
  double ref_yaw_rate_ = 0;  // |yaw rate| of the reference [rad/s]
  std::string grasped_;  // body held after the grasp
  Eigen::Vector3d grasp_offset_ = Eigen::Vector3d::Zero();  // object - tcp in the tool's yaw frame
  double grasp_yaw_offset_ = 0;                              // object yaw - tool yaw
};

/// gap-expert: subscribes SIM_TASK and ARM_STATE, publishes POLICY_ACTION and EXPERT_PHASE.
/// A new episode starts whenever SIM_TASK's task, seed or placement changes or its
/// elapsed_s goes backwards (a reset).
class ExpertNode {
 public:
  ExpertNode(gap::LcmNode& node, const ExpertConfig& config);
  ExpertNode(const ExpertNode&) = delete;
  ExpertNode& operator=(const ExpertNode&) = delete;

  /// Chunks published since the current episode started.
  int64_t chunks_this_episode() const noexcept { return episode_chunks_; }
  int64_t chunks_total() const noexcept { return total_chunks_; }
  const ExpertPlan& last_plan() const noexcept { return plan_; }

 private:
  void on_task(const gap::sim_task_t& task);
  /// Shifts chunk_'s positions by the execution-noise offset (DART), advancing it one plan.
  void perturb_chunk(bool free_space);

  ExpertConfig config_;
  ScriptedExpert expert_;
  gap::LatestSubscription<gap::arm_state_t> state_sub_;
  gap::LatestSubscription<gap::sim_task_t> task_sub_;
  gap::Publisher<gap::action_chunk_t> chunk_pub_;
  gap::Publisher<gap::action_chunk_t> label_pub_;  // EXPERT_ACTION, with execution noise only
  gap::Publisher<gap::expert_phase_t> phase_pub_;
  gap::action_chunk_t chunk_{};
  std::mt19937_64 dart_rng_;
  Eigen::Vector3d dart_offset_ = Eigen::Vector3d::Zero();
  gap::expert_phase_t phase_{};
  ExpertPlan plan_;
  int64_t session_ = 0;
  std::string episode_key_;
  double last_elapsed_ = -1;
  int64_t episode_chunks_ = 0;
  int64_t total_chunks_ = 0;
};

}  // namespace gap::sim_bridge
