#include "gap/sim_bridge/sim_node.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <cmath>

#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"

namespace gap::sim_bridge {

namespace {
std::vector<std::string> task_names() {
  std::vector<std::string> names;
  for (const auto& t : task_specs()) names.push_back(t.name);
  return names;
}
}  // namespace

void SimConfig::bind(gap::ConfigSchema& s) {
  s.add("sim.robot", &robot, {}, "robot description (robot.toml)");
  s.add("sim.models_dir", &models_dir, {}, "directory of the MJCF scenes");
  s.add("sim.clock", &clock, {"lockstep", "realtime"}, "lockstep: wait for each answer; realtime: paced by the wall clock");
  s.add("sim.lockstep_timeout_ms", &lockstep_timeout_ms, 0.0, 60000.0,
        "lockstep: wall-clock wait for the command answering a state before stepping anyway");
  s.add("sim.realtime_factor", &realtime_factor, 0.01, 100.0, "realtime: simulated seconds per wall-clock second");
  s.add("sim.task", &task, task_names(), "initial task");
  s.add("sim.seed", &seed, 0, INT64_MAX, "initial placement seed");
  s.add("sim.placement", &placement, {"id", "ood"}, "initial placement distribution");
  s.add("sim.perturbation", &perturbation, {"", "none", "table-color", "object-color", "lighting"},
        "initial visual perturbation");
  s.add("sim.sim_task_rate_hz", &sim_task_rate_hz, 0.1, 1000.0, "SIM_TASK rate (sim time)");
  s.add("sim.reset_time_gap_ms", &reset_time_gap_ms, 0.0, 10000.0,
        "the sim clock jumps this far at each reset (gap-servo re-initialises on a utime gap)");
  s.add("sim.auto_reset", &auto_reset, "reset to the next seed after success or the time limit (live demos)");
  s.add("sim.auto_reset_delay_s", &auto_reset_delay_s, 0.0, 60.0, "auto_reset: wait this long (sim time) first");
  s.add("sim.episode_events", &episode_events,
        "auto_reset: mark each episode on EPISODE (false when another process, e.g. gap-teleop, marks them)");
  s.add("drive.kp", &kp, 6, 6, 0.0, 5000.0, "MODE_POSITION / hold stiffness per joint [N m/rad]");
  s.add("drive.kd", &kd, 6, 6, 0.0, 500.0, "MODE_POSITION / hold damping per joint [N m s/rad]");
  s.add("drive.gravity_compensation", &gravity_compensation, "add gravity + Coriolis torques in every mode");
  s.add("drive.command_timeout_ms", &command_timeout_ms, 0.0, 10000.0,
        "hold position and flag FAULT_COMMAND_TIMEOUT after this long without a valid command (sim time; 0 = never)");
  s.add("drive.gripper_kp", &gripper_kp, 0.0, 5000.0, "finger position gain [N/m]");
  s.add("drive.gripper_kd", &gripper_kd, 0.0, 100.0, "finger damping [N s/m]");
  s.add("drive.gripper_force", &gripper_force, 0.0, 40.0, "finger force limit [N]");
  s.add("camera.enabled", &camera.enabled, "render and publish CAMERA_WRIST / CAMERA_FRONT");
  s.add("camera.width", &camera.width, 1, 640, "image width [px]");
  s.add("camera.height", &camera.height, 1, 480, "image height [px]");
  s.add("camera.rate_hz", &camera.rate_hz, 0.1, 100.0, "frame rate (sim time)");
  s.add("camera.names", &camera.names, "MJCF cameras to render: wrist -> CAMERA_WRIST, front -> CAMERA_FRONT");
}

DriveParams SimConfig::drive() const {
  DriveParams p;
  for (size_t i = 0; i < kArmJoints && i < kp.size() && i < kd.size(); ++i) {
    p.kp[i] = kp[i];
    p.kd[i] = kd[i];
  }
  p.gravity_compensation = gravity_compensation;
  p.command_timeout_s = command_timeout_ms * 1e-3;
  p.gripper_kp = gripper_kp;
  p.gripper_kd = gripper_kd;
  p.gripper_force = gripper_force;
  return p;
}

ResetRequest SimConfig::initial_reset() const {
  ResetRequest r;
  if (find_task(task) == nullptr) throw gap::ConfigError("config", "sim.task", "unknown task '" + task + "'");
  r.task = task;
  r.seed = static_cast<uint64_t>(seed);
  const auto p = parse_placement(placement);
  if (!p) throw gap::ConfigError("config", "sim.placement", "must be id or ood");
  r.placement = *p;
  const auto q = parse_perturbation(perturbation);
  if (!q) throw gap::ConfigError("config", "sim.perturbation", "unknown perturbation '" + perturbation + "'");
  r.perturbation = *q;
  return r;
}

namespace {
const char* channel_for_camera(const std::string& name) {
  if (name == "wrist") return gap::channels::kCameraWrist;
  if (name == "front") return gap::channels::kCameraFront;
  return nullptr;
}
}  // namespace

/// Realtime rendering beside the 1 kHz loop: the sim thread hands over qpos (try-lock, never
/// waits); this thread recomputes kinematics on its own mjData, renders and publishes.
struct SimNode::RenderThread {
  std::mutex mutex;
  std::condition_variable cv;
  bool request = false;
  bool stop = false;
  const mjModel* model = nullptr;
  int task_index = 0;
  std::string task_name;
  int64_t utime = 0;
  std::vector<double> qpos;
  std::atomic<uint64_t> frames{0};
  std::thread thread;

  void run(const CameraConfig& cc, const GlContextFactory& gl,
           std::vector<std::unique_ptr<gap::Publisher<gap::image_t>>>* pubs) {
    try {
      CameraRig rig(cc, gl);  // the GL context is current on this thread
      std::vector<mjData*> datas(task_specs().size(), nullptr);
      std::vector<gap::image_t> images(static_cast<size_t>(rig.count()));
      for (;;) {
        std::unique_lock<std::mutex> lock(mutex);
        cv.wait(lock, [this] { return request || stop; });
        if (stop) break;
        mjData*& d = datas[static_cast<size_t>(task_index)];
        if (d == nullptr) d = mj_makeData(model);
        std::copy(qpos.begin(), qpos.begin() + std::min<long>(model->nq, static_cast<long>(qpos.size())), d->qpos);
        mj_kinematics(model, d);
        mj_camlight(model, d);
        for (int i = 0; i < rig.count(); ++i) {
          rig.render(model, d, task_index, task_name, utime, i, &images[static_cast<size_t>(i)]);
        }
        request = false;
        lock.unlock();
        for (size_t i = 0; i < images.size(); ++i) (*pubs)[i]->publish(&images[i]);
        frames += images.size();
      }
      for (mjData* d : datas) {
        if (d != nullptr) mj_deleteData(d);
      }
    } catch (const std::exception& e) {
      GAP_LOG_ERROR("camera thread stopped: %s", e.what());
    }
  }
};

SimNode::SimNode(gap::LcmNode& node, const gap::RobotModel& robot, const SimConfig& config, GlContextFactory gl)
    : node_(node),
      config_(config),
      world_(std::make_unique<SimWorld>(robot, config.models_dir, config.drive())),
      state_pub_(node, gap::channels::kArmState),
      task_pub_(node, gap::channels::kSimTask),
      command_sub_(node, gap::channels::kArmCommand),
      estop_sub_(node, gap::channels::kEstop),
      control_sub_(node, gap::channels::kSimControl, 16),
      episode_pub_(node, gap::channels::kEpisode) {
  realtime_ = config.clock == "realtime";
  mark_episodes_ = config.auto_reset && config.episode_events;
  episode_.policy = "";  // gap-sim cannot tell who acts
  task_period_us_ = std::max<int64_t>(1000, std::llround(1e6 / config.sim_task_rate_hz));
  frame_period_us_ = std::max<int64_t>(1000, std::llround(1e6 / config.camera.rate_hz));
  if (config.camera.enabled && gl) {
    for (const auto& n : config.camera.names) {
      const char* ch = channel_for_camera(n);
      if (ch == nullptr) throw gap::ConfigError("config", "camera.names", "unknown camera '" + n + "' (wrist, front)");
      image_pubs_.push_back(std::make_unique<gap::Publisher<gap::image_t>>(
          node, ch, static_cast<size_t>(3 * config.camera.width * config.camera.height + 256)));
    }
    if (realtime_) {
      render_thread_ = std::make_unique<RenderThread>();
      render_thread_->qpos.reserve(256);
      render_thread_->thread = std::thread([this, gl] { render_thread_->run(config_.camera, gl, &image_pubs_); });
    } else {
      cameras_ = std::make_unique<CameraRig>(config.camera, gl);
      frames_.resize(config.camera.names.size());
    }
  } else if (config.camera.enabled) {
    GAP_LOG_WARN("camera.enabled but no GL backend linked: no camera frames");
  }
  command_sub_.on_message([this](const gap::arm_command_t& c) { on_command(c); });
  estop_sub_.on_message([this](const gap::estop_t& e) { on_estop(e); });
  // Pre-size the messages so that the first ticks do not allocate either.
  world_->fill_arm_state(&state_);
  reset(config.initial_reset());
}

SimNode::~SimNode() {
  if (render_thread_) {
    {
      std::lock_guard<std::mutex> lock(render_thread_->mutex);
      render_thread_->stop = true;
    }
    render_thread_->cv.notify_one();
    if (render_thread_->thread.joinable()) render_thread_->thread.join();
  }
}

void SimNode::end_episode_mark() noexcept {
  if (!episode_open_) return;
  episode_open_ = false;
  // Ended (success or the time limit, the delay since run out): its label. Cut short by a
  // SIM_CONTROL reset: no data.
  const bool ended = episode_end_us_ >= 0;
  episode_.success = ended && episode_success_;
  episode_.duration_s = static_cast<double>((ended ? episode_end_us_ : world_->time_us()) - episode_start_us_) * 1e-6;
  episode_.steps = 0;  // the policy's chunks are not the sim's to count
  episode_msg_ = gap::episode_event(episode_, ended ? gap::episode_t::EVENT_STOP : gap::episode_t::EVENT_DISCARD,
                                    world_->time_us());
  if (!ended) {
    episode_msg_.duration_s = episode_.duration_s;
    ++counters_.episodes_discarded;
  } else {
    ++counters_.episodes_stopped;
  }
  episode_pub_.publish(&episode_msg_);
}

void SimNode::reset(const ResetRequest& request) {
  if (mark_episodes_) end_episode_mark();
  if (!first_reset_) world_->skip_time_us(std::llround(config_.reset_time_gap_ms * 1e3));
  first_reset_ = false;
  episode_end_us_ = -1;
  episode_success_ = false;
  if (render_thread_) {
    // The render thread reads the model (colours, fixture poses) while it renders.
    std::lock_guard<std::mutex> lock(render_thread_->mutex);
    world_->reset(request);
  } else {
    world_->reset(request);
  }
  world_->fill_sim_task(&task_msg_);
  ++counters_.resets;
  // Publish SIM_TASK and a frame with the first state after a reset.
  next_task_us_ = world_->time_us();
  next_frame_us_ = world_->time_us();
  episode_start_due_ = mark_episodes_;
}

void SimNode::on_command(const gap::arm_command_t& c) noexcept {
  ++counters_.commands_received;
  if (!realtime_) {
    if (c.state_seq != state_seq_) {
      ++counters_.commands_stale;
      return;
    }
    if (answered_) {
      ++counters_.commands_duplicate;
      return;
    }
  } else {
    // Like a driver's command expiry: a command answers a state already published (utime at
    // most now) and one no older than the command timeout. A replayed or delayed command, or
    // one from before a sim restart (utime ahead of the new clock), does not move the arm.
    const int64_t now = world_->time_us();
    const auto max_age = static_cast<int64_t>(config_.command_timeout_ms * 1e3);
    if (c.utime > now || (max_age > 0 && c.utime < now - max_age)) {
      ++counters_.commands_stale;
      return;
    }
  }
  world_->set_command(c);  // rejected or not, this state has had its answer
  answered_ = true;
}

void SimNode::on_estop(const gap::estop_t& e) noexcept { world_->set_estop(e.engage); }

void SimNode::publish() noexcept {
  if (paused_) return;
  // Undecodable ARM_COMMANDs: counted by the subscription, flagged in this state.
  const uint64_t failures = command_sub_.counters().decode_failures;
  while (seen_decode_failures_ < failures) {
    ++seen_decode_failures_;
    ++counters_.decode_failures;
    world_->note_rejected();
  }
  const int64_t now = world_->time_us();
  if (episode_start_due_) {  // before the episode's first frame and state, as LockstepRunner does
    episode_start_due_ = false;
    episode_open_ = true;
    episode_start_us_ = now;
    episode_.episode = static_cast<int64_t>(counters_.episodes_started++);
    episode_.task = world_->task().name;  // short names: no allocation (small-string buffer)
    episode_.placement = placement_name(world_->placement());
    episode_.perturbation = perturbation_name(world_->perturbation());
    episode_.placement_seed = static_cast<int64_t>(world_->seed());
    episode_msg_ = gap::episode_event(episode_, gap::episode_t::EVENT_START, now);
    episode_pub_.publish(&episode_msg_);
  }
  // Lockstep: the frames due at this tick go out BEFORE its ARM_STATE, so that a node that
  // forms its observation when ARM_STATE arrives (gap-infer) has already received the frame
  // of the same tick, and a log records them in that order: the observation at tick t is
  // the ARM_STATE at t and, per camera, the newest frame with utime <= t received before it
  // (docs/dataset-format.md, "Alignment"). Realtime: the render thread publishes later.
  if (cameras_ && now >= next_frame_us_) {
    next_frame_us_ = now + frame_period_us_;
    try {
      for (int i = 0; i < cameras_->count(); ++i) {
        cameras_->render(*world_, i, &frames_[static_cast<size_t>(i)]);
        image_pubs_[static_cast<size_t>(i)]->publish(&frames_[static_cast<size_t>(i)]);
        ++counters_.frames_published;
      }
    } catch (const std::exception& e) {
      uint64_t suppressed = 0;
      if (warn_limiter_.allow(gap::monotonic_us(), &suppressed)) {
        gap::rt_log(gap::LogLevel::kError, "camera: %s", e.what());
      }
    }
  }
  world_->fill_arm_state(&state_);
  state_pub_.publish(&state_);
  state_seq_ = state_.seq;
  answered_ = false;
  ++counters_.states_published;
  if (now >= next_task_us_) {
    world_->fill_sim_task(&task_msg_);
    task_pub_.publish(&task_msg_);
    next_task_us_ = now + task_period_us_;
  }
  if (render_thread_ && now >= next_frame_us_) {
    next_frame_us_ = now + frame_period_us_;
    request_frame();
  }
}

void SimNode::request_frame() noexcept {
  RenderThread& rt = *render_thread_;
  counters_.frames_published = rt.frames.load();
  std::unique_lock<std::mutex> lock(rt.mutex, std::try_to_lock);
  if (!lock.owns_lock() || rt.request) {
    ++counters_.frames_skipped;
    return;
  }
  const mjModel* m = world_->model();
  const mjData* d = world_->data();
  rt.model = m;
  rt.task_index = world_->task_index();
  rt.task_name = world_->task().name;
  rt.utime = world_->time_us();
  rt.qpos.assign(d->qpos, d->qpos + m->nq);  // within the reserved capacity
  rt.request = true;
  lock.unlock();
  rt.cv.notify_one();
}

void SimNode::handle_control(const gap::sim_control_t& c) noexcept {
  switch (c.command) {
    case gap::sim_control_t::COMMAND_PAUSE:
      paused_ = true;
      return;
    case gap::sim_control_t::COMMAND_RESUME:
      paused_ = false;
      return;
    case gap::sim_control_t::COMMAND_RESET: {
      const auto placement = parse_placement(c.placement.empty() ? "id" : c.placement);
      const auto perturbation = parse_perturbation(c.perturbation);
      if ((!c.task.empty() && find_task(c.task) == nullptr) || !placement || !perturbation) {
        ++counters_.controls_rejected;
        gap::rt_log(gap::LogLevel::kWarn, "SIM_CONTROL reset rejected: task '%s' placement '%s' perturbation '%s'",
                    c.task.c_str(), c.placement.c_str(), c.perturbation.c_str());
        return;
      }
      ResetRequest r;
      r.task = c.task;
      r.seed = static_cast<uint64_t>(c.seed);
      r.placement = *placement;
      r.perturbation = *perturbation;
      try {
        reset(r);
      } catch (const std::exception& e) {
        ++counters_.controls_rejected;
        gap::rt_log(gap::LogLevel::kError, "SIM_CONTROL reset failed: %s", e.what());
      }
      return;
    }
    default:
      ++counters_.controls_rejected;
      return;
  }
}

void SimNode::advance() noexcept {
  if (!paused_) {
    if (!answered_ && !realtime_) ++counters_.commands_missing;
    world_->step();
  }
  // After the step: a reset's state is the next one published (elapsed_s = 0).
  while (control_sub_.pop_into(&control_scratch_)) handle_control(control_scratch_);
  if (config_.auto_reset && !paused_) {
    const int64_t now = world_->time_us();
    if (episode_end_us_ < 0 && (world_->success() || world_->elapsed_s() >= world_->task().time_limit_s)) {
      episode_end_us_ = now;
      episode_success_ = world_->success();
    }
    if (episode_end_us_ >= 0 && static_cast<double>(now - episode_end_us_) * 1e-6 >= config_.auto_reset_delay_s) {
      ResetRequest r;
      r.seed = world_->seed() + 1;
      r.placement = world_->placement();
      r.perturbation = world_->perturbation();
      try {
        reset(r);
      } catch (const std::exception& e) {
        gap::rt_log(gap::LogLevel::kError, "auto reset failed: %s", e.what());
        episode_end_us_ = -1;
      }
    }
  }
}

bool SimNode::lockstep_tick(int max_pumps) noexcept {
  publish();
  for (int i = 0; i < max_pumps && !answered_; ++i) node_.handle_pending();
  const bool answered = answered_;
  advance();
  return answered;
}

void SimNode::run(const std::function<bool()>& stop) {
  if (realtime_) {
    run_realtime(stop);
  } else {
    run_lockstep(stop);
  }
}

void SimNode::run_lockstep(const std::function<bool()>& stop) {
  const int64_t timeout_us = std::llround(config_.lockstep_timeout_ms * 1e3);
  while (!stop()) {
    publish();
    const int64_t deadline = gap::monotonic_us() + timeout_us;
    node_.handle_pending();
    while (!answered_ && !paused_) {
      const int64_t left = deadline - gap::monotonic_us();
      if (left <= 0 || stop()) break;
      node_.handle_for(static_cast<int>(std::min<int64_t>(left / 1000 + 1, 100)));
    }
    if (paused_) node_.handle_for(10);  // idle until RESUME
    advance();
  }
}

void SimNode::run_realtime(const std::function<bool()>& stop) {
  const double tick_us = 1000.0 / config_.realtime_factor;
  int64_t start = gap::monotonic_us();
  int64_t ticks = 0;
  while (!stop()) {
    publish();
    ++ticks;
    int64_t deadline = start + static_cast<int64_t>(std::llround(static_cast<double>(ticks) * tick_us));
    const int64_t now = gap::monotonic_us();
    if (now > deadline + 100000) {  // more than 100 ms behind (host hiccup): re-anchor, do not sprint
      start = now - static_cast<int64_t>(std::llround(static_cast<double>(ticks) * tick_us));
      deadline = now;
    }
    gap::sleep_until_monotonic_us(deadline);
    node_.handle_pending();
    if (paused_) {
      node_.handle_for(10);
      start = gap::monotonic_us() - static_cast<int64_t>(std::llround(static_cast<double>(ticks) * tick_us));
    }
    advance();
  }
}

}  // namespace gap::sim_bridge
