#pragma once
/// @file sim_node.hpp
/// SimNode: gap-sim as a library class. It speaks exactly the wire protocol of a real arm
/// driver (ARM_STATE out, ARM_COMMAND in) plus the simulation-only channels SIM_TASK,
/// SIM_CONTROL and the cameras, on a shared gap::LcmNode.
///
/// Lockstep in one process over memq:// (deterministic, as fast as the machine allows):
/// @code
///   gap::LcmNode node("memq://");
///   gap::sim_bridge::SimNode sim(node, robot, config);
///   gap::controller::ServoNode servo(node, robot, servo_config);  // or anything that answers
///   for (;;) {
///     sim.publish();                               // cameras when due, ARM_STATE(k), SIM_TASK when due
///     while (!sim.command_ready()) node.handle_pending();  // the answer: state_seq == k
///     sim.advance();                               // apply it, simulate tick k -> k+1
///   }
/// @endcode
/// lockstep_tick() is that loop body with a bound on the pumping. Same seed + same commands
/// -> bit-identical ARM_STATE payloads.
///
/// Realtime: the caller publishes, waits until the next millisecond of the (scaled) wall
/// clock, handles what arrived and advances with the newest command whatever state it
/// answered (see run_realtime()). Cameras then render in a thread of their own from a copy
/// of the joint state (mj_kinematics), so that software rendering does not stall ARM_STATE.
///
/// utime is simulated time in both clocks and stays monotonic across resets.

#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/image_t.hpp>
#include <gap/sim_control_t.hpp>
#include <gap/sim_task_t.hpp>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/episode.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/sim_bridge/camera.hpp"
#include "gap/sim_bridge/world.hpp"

namespace gap::sim_bridge {

/// gap-sim's configuration (config/sim.toml; keys in docs/sim_bridge.md).
struct SimConfig {
  std::string robot = gap::default_robot_path();  ///< sim.robot: robot.toml
  std::string models_dir = default_models_dir();  ///< sim.models_dir: MJCF scenes
  std::string clock = "lockstep";                 ///< sim.clock: "lockstep" | "realtime"
  /// sim.lockstep_timeout_ms: gap-sim's own lockstep loop waits this long (wall clock) for the
  /// command answering a state before stepping anyway with the last valid command.
  double lockstep_timeout_ms = 50.0;
  double realtime_factor = 1.0;     ///< sim.realtime_factor: realtime pace (2 = twice as fast)
  std::string task = "pick_place";  ///< sim.task: initial task
  int64_t seed = 0;                 ///< sim.seed: initial placement seed
  std::string placement = "id";     ///< sim.placement: "id" | "ood"
  std::string perturbation;         ///< sim.perturbation: "", "table-color", "object-color", "lighting"
  double sim_task_rate_hz = 10.0;   ///< sim.sim_task_rate_hz: SIM_TASK rate (sim time)
  /// sim.reset_time_gap_ms: the sim clock jumps this far at every reset after the first, so
  /// that gap-servo (max_state_gap_ms) re-initialises from the new state.
  double reset_time_gap_ms = 100.0;
  /// sim.auto_reset: after success or the time limit (plus auto_reset_delay_s), reset to the
  /// next seed by itself (live demos: launch/sim.toml).
  bool auto_reset = false;
  double auto_reset_delay_s = 1.0;  ///< sim.auto_reset_delay_s
  /// sim.episode_events: with auto_reset, mark each episode on EPISODE (start before its
  /// first ARM_STATE; stop with the success label just before the next reset; a discard when
  /// a SIM_CONTROL reset cuts it short), so that a live recording is a dataset as is. Set it
  /// false when someone else marks episodes (gap-teleop): one marker per bus.
  bool episode_events = true;
  /// drive.*: the joint drives' gains, see DriveParams.
  std::vector<double> kp{600, 600, 400, 150, 150, 80};
  std::vector<double> kd{50, 50, 40, 8, 8, 5};
  bool gravity_compensation = true;
  double command_timeout_ms = 100.0;
  double gripper_kp = 500.0;
  double gripper_kd = 5.0;
  double gripper_force = 20.0;
  CameraConfig camera;  ///< camera.*

  /// Registers every key above with `schema`.
  void bind(gap::ConfigSchema& schema);
  /// The DriveParams these keys describe.
  DriveParams drive() const;
  /// The initial reset request these keys describe. @throws gap::ConfigError on bad names.
  ResetRequest initial_reset() const;
};

/// Totals since construction (the world's own command counters are in SimWorld::counters()).
struct SimNodeCounters {
  uint64_t states_published = 0;
  uint64_t commands_received = 0;
  uint64_t commands_stale = 0;      ///< lockstep: answered another state; realtime: utime ahead of the
                                    ///< sim or older than drive.command_timeout_ms (ignored)
  uint64_t commands_duplicate = 0;  ///< lockstep: a second answer to the same state (ignored)
  uint64_t commands_missing = 0;    ///< lockstep ticks advanced without an answer
  uint64_t decode_failures = 0;     ///< undecodable ARM_COMMAND payloads (counted as rejected)
  uint64_t resets = 0;
  uint64_t controls_rejected = 0;   ///< SIM_CONTROL with an unknown task, placement or perturbation
  uint64_t frames_published = 0;
  uint64_t frames_skipped = 0;      ///< realtime: the render thread was still busy with the last frame
  uint64_t episodes_started = 0;    ///< sim.episode_events: EPISODE starts published
  uint64_t episodes_stopped = 0;    ///< ... stops (success or time limit)
  uint64_t episodes_discarded = 0;  ///< ... discards (a SIM_CONTROL reset before the episode ended)
};

class SimNode {
 public:
  /// Loads the scenes, subscribes ARM_COMMAND, SIM_CONTROL and ESTOP, resets to the
  /// configured task. `gl` creates the offscreen GL context for the cameras; with an empty
  /// factory (or camera.enabled = false) no camera is rendered.
  /// @throws SimError, gap::ConfigError, CameraError
  SimNode(gap::LcmNode& node, const gap::RobotModel& robot, const SimConfig& config,
          GlContextFactory gl = {});
  ~SimNode();
  SimNode(const SimNode&) = delete;
  SimNode& operator=(const SimNode&) = delete;

  /// Publish ARM_STATE of the current tick k, and SIM_TASK / camera frames when due (in sim
  /// time). Does nothing while paused. Allocation-free apart from camera frames and LCM's
  /// memq provider (which copies each message).
  void publish() noexcept;
  /// True once a command answering the last published state (state_seq == its seq) arrived.
  bool command_ready() const noexcept { return answered_; }
  /// Unless paused, simulate one tick with the active command (the answer to k if it came,
  /// else the last valid one); then handle pending SIM_CONTROL (reset, pause, resume), so a
  /// reset's first state is the next one published.
  void advance() noexcept;
  /// publish(); node.handle_pending() until command_ready() or max_pumps rounds; advance().
  /// @return true if the command for this tick arrived in time.
  bool lockstep_tick(int max_pumps = 8) noexcept;
  /// gap-sim's loop until `stop()` returns true: lockstep (waiting up to
  /// lockstep_timeout_ms of wall clock per tick) or realtime (paced by the wall clock).
  void run(const std::function<bool()>& stop);

  /// Reset now (the same as a SIM_CONTROL RESET, but immediate). @throws SimError
  void reset(const ResetRequest& request);
  bool paused() const noexcept { return paused_; }
  /// seq of the last published ARM_STATE (-1 before the first).
  int64_t state_seq() const noexcept { return state_seq_; }
  SimWorld& world() noexcept { return *world_; }
  const SimWorld& world() const noexcept { return *world_; }
  const SimNodeCounters& counters() const noexcept { return counters_; }
  /// The last published ARM_STATE.
  const gap::arm_state_t& last_state() const noexcept { return state_; }

 private:
  void on_command(const gap::arm_command_t& command) noexcept;
  void on_estop(const gap::estop_t& estop) noexcept;
  void handle_control(const gap::sim_control_t& control) noexcept;
  void run_lockstep(const std::function<bool()>& stop);
  void run_realtime(const std::function<bool()>& stop);
  void request_frame() noexcept;
  void end_episode_mark() noexcept;

  struct RenderThread;

  gap::LcmNode& node_;
  SimConfig config_;
  std::unique_ptr<SimWorld> world_;
  std::unique_ptr<CameraRig> cameras_;          // lockstep: rendered inline (deterministic)
  std::unique_ptr<RenderThread> render_thread_;  // realtime: rendered beside the 1 kHz loop
  gap::Publisher<gap::arm_state_t> state_pub_;
  gap::Publisher<gap::sim_task_t> task_pub_;
  std::vector<std::unique_ptr<gap::Publisher<gap::image_t>>> image_pubs_;
  gap::LatestSubscription<gap::arm_command_t> command_sub_;
  gap::LatestSubscription<gap::estop_t> estop_sub_;
  gap::QueuedSubscription<gap::sim_control_t> control_sub_;
  gap::Publisher<gap::episode_t> episode_pub_;
  gap::arm_state_t state_{};
  gap::sim_task_t task_msg_{};
  gap::sim_control_t control_scratch_{};
  std::vector<gap::image_t> frames_;
  int64_t state_seq_ = -1;
  bool answered_ = false;
  bool paused_ = false;
  bool realtime_ = false;
  int64_t next_task_us_ = 0;
  int64_t episode_end_us_ = -1;  // auto_reset: when success / the time limit was first seen
  bool episode_success_ = false;  // auto_reset: success (not the time limit) ended it
  // sim.episode_events (with auto_reset): the episode being marked.
  bool mark_episodes_ = false;
  bool episode_open_ = false;
  bool episode_start_due_ = false;  // published with the next state, the episode's first
  int64_t episode_start_us_ = 0;
  gap::EpisodeResult episode_{};
  gap::episode_t episode_msg_{};
  bool first_reset_ = true;
  int64_t task_period_us_ = 100000;
  int64_t next_frame_us_ = 0;
  int64_t frame_period_us_ = 100000;
  uint64_t seen_decode_failures_ = 0;
  SimNodeCounters counters_{};
  gap::RateLimiter warn_limiter_{1000000};
};

}  // namespace gap::sim_bridge
