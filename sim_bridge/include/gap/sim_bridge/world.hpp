#pragma once
/// @file world.hpp
/// SimWorld: the MuJoCo side of gap-sim without any LCM. It owns one compiled model per task
/// (all loaded at construction, so switching task later allocates nothing), applies
/// ARM_COMMANDs at physics rate, and fills ARM_STATE and SIM_TASK messages.
///
/// Real-time contract: after construction, set_command(), step(), fill_arm_state() and
/// fill_sim_task() allocate nothing and throw nothing (tests/sim_bridge counts allocations).
/// reset() may allocate only when a task is used for the first time with a new SIM_TASK size.

#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/sim_task_t.hpp>

#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "gap/common/robot_model.hpp"
#include "gap/sim_bridge/tasks.hpp"

struct mjModel_;
struct mjData_;

namespace gap::sim_bridge {

/// Number of arm joints gap-sim simulates (the gap6 chain).
inline constexpr int kArmJoints = 6;

/// Thrown when a scene cannot be loaded or does not match the robot description.
class SimError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Default directory of the MJCF scenes: $GAP_SIM_MODELS if set, else sim_bridge/models of
/// the source tree this was built from.
std::string default_models_dir();

/// Low-level gains of the simulated joint drives (what a real arm's firmware would own).
struct DriveParams {
  /// MODE_POSITION (and the internal hold) PD gains [N m/rad], [N m s/rad].
  std::array<double, kArmJoints> kp{{600, 600, 400, 150, 150, 80}};
  std::array<double, kArmJoints> kd{{50, 50, 40, 8, 8, 5}};
  /// MODE_IMPEDANCE gains are clamped to [0, max]; the maxima keep the explicit PD stable
  /// at 1 kHz with the arm's armature.
  std::array<double, kArmJoints> kp_max{{2400, 2400, 1600, 600, 600, 320}};
  std::array<double, kArmJoints> kd_max{{150, 150, 120, 30, 30, 20}};
  /// MODE_DAMPING gains when the command's kd is zero.
  std::array<double, kArmJoints> damping_kd{{20, 20, 15, 4, 4, 2}};
  /// Add MuJoCo's bias force (gravity + Coriolis) in every mode, as an arm controller does.
  bool gravity_compensation = true;
  double gripper_kp = 500.0;       ///< [N/m] finger position gain
  double gripper_kd = 5.0;         ///< [N s/m]
  double gripper_force = 20.0;     ///< [N] per finger
  /// Without a fresh valid command for this long [s of sim time], hold the current position
  /// and raise FAULT_COMMAND_TIMEOUT (0 disables).
  double command_timeout_s = 0.1;
};

/// What set_command() did with a command.
enum class CommandResult {
  kAccepted,  ///< applied as is
  kClamped,   ///< applied after clamping to the limits (FAULT_COMMAND_CLAMPED)
  kRejected,  ///< NaN/Inf, wrong size or unknown mode: the previous command stays (FAULT_COMMAND_REJECTED)
};

/// Totals since construction.
struct CommandCounters {
  uint64_t accepted = 0;
  uint64_t clamped = 0;
  uint64_t rejected = 0;   ///< includes undecodable payloads reported through note_rejected()
  uint64_t timeouts = 0;   ///< transitions into the timeout hold
};

/// A reset request (SIM_CONTROL RESET or the API).
struct ResetRequest {
  std::string task;                 ///< "" keeps the current task
  uint64_t seed = 0;
  Placement placement = Placement::kInDistribution;
  Perturbation perturbation = Perturbation::kNone;
};

class SimWorld {
 public:
  /// Loads every task scene from `models_dir` and checks that the arm in each one matches
  /// `robot` (joint names, order, limits).
  /// @throws SimError naming the scene and the problem.
  SimWorld(const RobotModel& robot, const std::string& models_dir, const DriveParams& drive = {});
  ~SimWorld();
  SimWorld(const SimWorld&) = delete;
  SimWorld& operator=(const SimWorld&) = delete;

  /// Switch task (if named), place the objects for (seed, placement), apply the visual
  /// perturbation, put the arm at the home pose and the gripper open, zero the episode clock.
  /// The sim clock (time_us) keeps running: utime stays monotonic across resets.
  /// @throws SimError for an unknown task name.
  void reset(const ResetRequest& request);

  /// Validate, clamp and adopt a command (see CommandResult). Never throws.
  CommandResult set_command(const gap::arm_command_t& command) noexcept;
  /// Count a command that could not even be decoded, and flag it in the next ARM_STATE.
  void note_rejected() noexcept;
  /// Engage or release the e-stop: engaged = hold the current position, FAULT_ESTOP.
  void set_estop(bool engaged) noexcept;

  /// One physics tick (1 ms): compute the drive torques from the active command, integrate.
  void step() noexcept;

  /// Fill an ARM_STATE for the current tick (seq is left to the publisher). The message's
  /// arrays are resized at most once. Clears the per-tick fault flags.
  void fill_arm_state(gap::arm_state_t* state) noexcept;
  /// Fill a SIM_TASK for the current tick (seq is left to the publisher).
  void fill_sim_task(gap::sim_task_t* task) noexcept;

  /// The current task's success predicate on the current state: goal_reached() and
  /// object_released_at_rest() (docs/sim_bridge.md, "Tasks").
  bool success() const noexcept;
  /// The task's geometric goal alone (where the object is), held or not.
  bool goal_reached() const noexcept;
  /// The release rule every task's success shares: the task's object (SIM_TASK object 0) is
  /// let go of (gripper opening > 0.7), at rest (centre-of-mass speed < 0.02 m/s) and touches
  /// no arm geom (fingers, palm, links).
  bool object_released_at_rest() const noexcept;
  /// Jump the sim clock forward without simulating (gap-sim does this at a reset, so that
  /// gap-servo sees a utime gap and re-initialises from the new state).
  void skip_time_us(int64_t dt_us) noexcept {
    if (dt_us > 0) {
      time_us_ += dt_us;
      reset_time_us_ += dt_us;
      last_valid_us_ += dt_us;
    }
  }
  /// Simulated time since construction [us].
  int64_t time_us() const noexcept { return time_us_; }
  /// Simulated time since the last reset [s].
  double elapsed_s() const noexcept;
  const TaskSpec& task() const noexcept { return *task_; }
  uint64_t seed() const noexcept { return seed_; }
  Placement placement() const noexcept { return placement_; }
  Perturbation perturbation() const noexcept { return perturbation_; }
  const CommandCounters& counters() const noexcept { return counters_; }
  /// seq of the last applied command (-1: none since construction).
  int64_t last_command_seq() const noexcept { return last_command_seq_; }

  /// Joint positions [rad] and gripper opening [0,1] now.
  std::array<double, kArmJoints> arm_q() const noexcept;
  double gripper_opening() const noexcept;

  /// Test/tool access: set an arm configuration (velocities zeroed) and recompute kinematics.
  void set_arm_q(const std::array<double, kArmJoints>& q, double gripper_opening) noexcept;
  /// Test/tool access: move a body (free object or fixture) to a pose, zero its velocity,
  /// recompute kinematics. @throws SimError for an unknown body.
  void set_body_pose(const std::string& body, const std::array<double, 3>& position,
                     const std::array<double, 4>& quat_wxyz);
  /// Body pose in the base frame (world = base frame). @throws SimError for an unknown body.
  void body_pose(const std::string& body, std::array<double, 3>* position,
                 std::array<double, 4>* quat_wxyz) const;
  /// The tcp site pose (MuJoCo's view of the end effector).
  void tcp_pose(std::array<double, 3>* position, std::array<double, 9>* rotation_row_major) const noexcept;

  /// The compiled model and data of the current task (for rendering and tests).
  const mjModel_* model() const noexcept;
  mjData_* data() noexcept;
  /// Index of the current task in task_specs().
  int task_index() const noexcept { return task_index_; }

 private:
  struct Scene;
  struct Active;
  void compute_controls() noexcept;
  void hold_here() noexcept;
  void apply_perturbation() noexcept;

  std::vector<std::unique_ptr<Scene>> scenes_;
  std::unique_ptr<Active> active_;
  std::array<JointLimits, kArmJoints> limits_{};
  DriveParams drive_;
  std::array<double, kArmJoints> home_{};
  double finger_max_ = 0.04;   // [m] per finger at opening 1
  double gripper_rate_ = 2.0;  // [1/s]
  const TaskSpec* task_ = nullptr;
  int task_index_ = 0;
  uint64_t seed_ = 0;
  Placement placement_ = Placement::kInDistribution;
  Perturbation perturbation_ = Perturbation::kNone;
  int64_t time_us_ = 0;
  int64_t reset_time_us_ = 0;
  int64_t last_valid_us_ = 0;
  int64_t last_command_seq_ = -1;
  int32_t pending_flags_ = 0;
  CommandCounters counters_{};
};

}  // namespace gap::sim_bridge
