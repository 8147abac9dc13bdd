#include "gap/sim_bridge/expert.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>

#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/sim_bridge/tasks.hpp"

namespace gap::sim_bridge {

void ExpertConfig::bind(gap::ConfigSchema& s) {
  s.add("expert.horizon", &horizon, 1, 100, "chunk length L (steps)");
  s.add("expert.dt", &dt, 0.01, 1.0, "time between chunk steps [s]");
  s.add("expert.speed", &speed, 0.01, 1.0, "reference speed in free space [m/s]");
  s.add("expert.slow_speed", &slow_speed, 0.005, 1.0, "reference speed near contact [m/s]");
  s.add("expert.yaw_speed", &yaw_speed, 0.05, 5.0, "reference yaw rate [rad/s]");
  s.add("expert.acceleration", &acceleration, 0.05, 20.0,
        "reference acceleration and deceleration along each segment [m/s^2]");
  s.add("expert.yaw_acceleration", &yaw_acceleration, 0.1, 50.0, "reference yaw acceleration [rad/s^2]");
  s.add("expert.position_tolerance", &position_tolerance, 0.0005, 0.05, "a waypoint counts as reached within this [m]");
  s.add("expert.noise_std", &noise_std, 0.0, 0.05, "random offsets of free-space waypoints [m] (diverse demonstrations)");
  s.add("expert.noise_seed", &noise_seed, 0, INT64_MAX, "mixed with the episode seed for the noise");
  s.add("expert.dart_std", &dart_std, 0.0, 0.1,
        "execution noise [m] in free space (DART); the clean chunk goes to EXPERT_ACTION (0: off)");
  s.add("expert.dart_tau", &dart_tau, 0.05, 10.0, "correlation time of the execution noise [s]");
  s.add("expert.time_consistent", &time_consistent,
        "chunks run on through the next waypoints (false: hold at the current one, the old labels)");
  s.add("expert.source", &source, {}, "POLICY_ACTION.source prefix (\"expert:<task>\")");
}

namespace {

constexpr double kPi = M_PI;

double wrap(double a) { return std::atan2(std::sin(a), std::cos(a)); }
/// The angle equal to `a` modulo `period` that is closest to `near`.
double nearest(double a, double near, double period) {
  return a + period * std::round((near - a) / period);
}
double yaw_of(const double quat_wxyz[4]) {
  const Eigen::Quaterniond q(quat_wxyz[0], quat_wxyz[1], quat_wxyz[2], quat_wxyz[3]);
  const Eigen::Matrix3d r = q.normalized().toRotationMatrix();
  return std::atan2(r(1, 0), r(0, 0));
}
/// Tool pointing down, rotated by yaw about the vertical: Rz(yaw) * Rx(pi) = (0, cos, sin, 0).
void tool_down_quat(double yaw, double out[4]) {
  out[0] = 0.0;
  out[1] = std::cos(0.5 * yaw);
  out[2] = std::sin(0.5 * yaw);
  out[3] = 0.0;
}
/// One step of a trapezoidal speed profile toward a target `dist` ahead: speed up by a dt,
/// cap at vmax, and never go faster than what still stops at the target with deceleration a
/// when stepping every dt (stopping from s covers s^2 / 2a + s dt / 2). Updates `speed`;
/// returns the distance to advance (the whole rest on arrival, where the speed drops to 0).
double eased_step(double dist, double vmax, double a, double dt, double* speed) {
  const double h = 0.5 * a * dt;
  const double stop = -h + std::sqrt(h * h + 2.0 * a * std::max(dist, 0.0));
  const double s = std::min({*speed + a * dt, vmax, stop});
  const double step = s * dt;
  if (step >= dist) {
    *speed = 0.0;
    return dist;
  }
  *speed = s;
  return step;
}
Eigen::Vector3d rot_z(double yaw, const Eigen::Vector3d& v) {
  return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * v;
}

}  // namespace

ScriptedExpert::ScriptedExpert(const ExpertConfig& config) : config_(config) {}

bool ScriptedExpert::start(const std::string& task, uint64_t seed) {
  if (find_task(task) == nullptr) return false;
  task_ = task;
  seed_ = seed;
  rng_.seed(seed * 0x9E3779B97F4A7C15ull ^ static_cast<uint64_t>(config_.noise_seed));
  waypoints_.clear();
  current_ = 0;
  built_ = false;
  post_grasp_built_ = false;
  waited_s_ = 0;
  grasped_.clear();
  return true;
}

bool ScriptedExpert::object(const gap::sim_task_t& task, const char* name, Eigen::Vector3d* p, double* yaw) const {
  for (int i = 0; i < task.num_objects; ++i) {
    const size_t k = static_cast<size_t>(i);
    if (task.object_name[k] == name) {
      *p = Eigen::Vector3d(task.object_position[k][0], task.object_position[k][1], task.object_position[k][2]);
      const double q[4] = {task.object_orientation[k][0], task.object_orientation[k][1], task.object_orientation[k][2],
                           task.object_orientation[k][3]};
      if (yaw != nullptr) *yaw = yaw_of(q);
      return true;
    }
  }
  return false;
}

Eigen::Vector3d ScriptedExpert::jitter() {
  if (config_.noise_std <= 0.0) return Eigen::Vector3d::Zero();
  std::normal_distribution<double> n(0.0, config_.noise_std);
  auto clip = [&](double v) { return std::clamp(v, -2 * config_.noise_std, 2 * config_.noise_std); };
  return Eigen::Vector3d(clip(n(rng_)), clip(n(rng_)), 0.0);
}

// Phases before the grasp: locate (above the grasp point), approach (down), grasp (close).
void ScriptedExpert::build(const gap::arm_state_t& state, const gap::sim_task_t& task) {
  waypoints_.clear();
  const Eigen::Vector3d tcp(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
  ref_p_ = tcp;
  ref_yaw_ = yaw_of(state.ee_orientation);
  ref_g_ = state.gripper;
  ref_speed_ = 0.0;
  ref_yaw_rate_ = 0.0;
  Eigen::Vector3d grasp = tcp;
  double yaw = ref_yaw_;
  double close_to = 0.0;
  double open_to = 1.0;
  double locate_z = 0.12;
  Eigen::Vector3d p;
  double oyaw = 0;
  if (task_ == "pick_place" && object(task, "cylinder", &p, &oyaw)) {
    grasped_ = "cylinder";
    grasp = Eigen::Vector3d(p.x(), p.y(), 0.02);
  } else if (task_ == "stack" && object(task, "red_cube", &p, &oyaw)) {
    grasped_ = "red_cube";
    grasp = Eigen::Vector3d(p.x(), p.y(), 0.015);
    yaw = nearest(oyaw, ref_yaw_, kPi / 2);  // a cube: any face pair
  } else if (task_ == "assembly" && object(task, "nut", &p, &oyaw)) {
    grasped_ = "nut";
    const Eigen::Vector3d handle = p + rot_z(oyaw, Eigen::Vector3d(-0.056, 0, 0));
    grasp = Eigen::Vector3d(handle.x(), handle.y(), 0.013);
    yaw = nearest(oyaw, ref_yaw_, kPi);  // fingers close across the handle
  } else if (task_ == "push_wall" && object(task, "puck", &p, &oyaw)) {
    grasped_ = "puck";
    grasp = Eigen::Vector3d(p.x(), p.y(), 0.012);
    close_to = 0.25;  // cage the puck: it slides on the table
    open_to = 0.75;   // narrower fingers: the wall may be close
    locate_z = 0.10;
  } else if (task_ == "threading" && object(task, "pin", &p, &oyaw)) {
    grasped_ = "pin";
    grasp = Eigen::Vector3d(p.x(), p.y(), 0.035);
    yaw = nearest(oyaw, ref_yaw_, kPi);  // fingers close across the pin's thin side
    locate_z = 0.15;
  }
  Waypoint w;
  w.phase = 0;  // locate
  w.p = Eigen::Vector3d(grasp.x(), grasp.y(), locate_z) + jitter();
  w.yaw = yaw;
  w.gripper = open_to;
  w.tolerance = 0.02;
  waypoints_.push_back(w);
  w.p = Eigen::Vector3d(grasp.x(), grasp.y(), locate_z);  // settle exactly above
  w.tolerance = 0;
  waypoints_.push_back(w);
  w.phase = 1;  // approach
  w.p = grasp;
  w.slow = true;
  waypoints_.push_back(w);
  w.phase = 2;  // grasp
  w.gripper = close_to;
  w.wait_s = 0.7;
  waypoints_.push_back(w);
  grasp_end_ = waypoints_.size();
  built_ = true;
}

// Phases after the grasp, planned from where the object actually sits in the hand.
void ScriptedExpert::build_after_grasp(const gap::arm_state_t& state, const gap::sim_task_t& task) {
  const Eigen::Vector3d tcp(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
  const double tool_yaw = yaw_of(state.ee_orientation);
  Eigen::Vector3d obj;
  double obj_yaw = 0;
  if (!object(task, grasped_.c_str(), &obj, &obj_yaw)) obj = tcp;
  grasp_offset_ = rot_z(-tool_yaw, obj - tcp);
  grasp_yaw_offset_ = wrap(obj_yaw - tool_yaw);
  // Tool pose that puts the held object's origin at `goal` with the tool at `yaw`.
  auto tcp_for = [&](const Eigen::Vector3d& goal, double yaw) -> Eigen::Vector3d { return goal - rot_z(yaw, grasp_offset_); };
  const Waypoint& last = waypoints_.back();
  double yaw = last.yaw;
  const double g_hold = last.gripper;
  auto add = [&](int phase, const Eigen::Vector3d& p, double gripper, bool slow, double wait, double tol = 0) {
    Waypoint w;
    w.phase = phase;
    w.p = p;
    w.yaw = yaw;
    w.gripper = gripper;
    w.slow = slow;
    w.wait_s = wait;
    w.tolerance = tol;
    waypoints_.push_back(w);
  };
  Eigen::Vector3d goal;
  double gyaw = 0;
  if (task_ == "pick_place" && object(task, "target", &goal, &gyaw)) {
    const double lift = 0.12;
    add(3, Eigen::Vector3d(tcp.x(), tcp.y(), lift), g_hold, false, 0, 0.02);
    const Eigen::Vector3d above = tcp_for(Eigen::Vector3d(goal.x(), goal.y(), 0.0), yaw);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift) + jitter(), g_hold, false, 0, 0.02);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift), g_hold, false, 0);
    const double z = 0.033 - grasp_offset_.z();  // cylinder centre just above its resting height
    add(4, Eigen::Vector3d(above.x(), above.y(), z), g_hold, true, 0);
    add(4, Eigen::Vector3d(above.x(), above.y(), z), 1.0, false, 0.4);
    add(4, Eigen::Vector3d(above.x(), above.y(), lift), 1.0, false, 0);
  } else if (task_ == "stack" && object(task, "green_cube", &goal, &gyaw)) {
    const double lift = 0.14;
    add(3, Eigen::Vector3d(tcp.x(), tcp.y(), lift), g_hold, false, 0, 0.02);
    const Eigen::Vector3d above = tcp_for(Eigen::Vector3d(goal.x(), goal.y(), 0.0), yaw);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift) + jitter(), g_hold, false, 0, 0.02);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift), g_hold, false, 0.2, 0.003);
    const double z = goal.z() + 0.025 + 0.020 + 0.004 - grasp_offset_.z();
    add(4, Eigen::Vector3d(above.x(), above.y(), z), g_hold, true, 0.2, 0.003);
    add(4, Eigen::Vector3d(above.x(), above.y(), z), 1.0, false, 0.5);
    add(4, Eigen::Vector3d(above.x(), above.y(), lift), 1.0, false, 0);
  } else if (task_ == "assembly" && object(task, "peg", &goal, &gyaw)) {
    const double lift = 0.13;
    add(3, Eigen::Vector3d(tcp.x(), tcp.y(), lift), g_hold, false, 0, 0.02);
    const Eigen::Vector3d above = tcp_for(Eigen::Vector3d(goal.x(), goal.y(), 0.0), yaw);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift) + jitter(), g_hold, false, 0, 0.02);
    // Hover with the ring just above the peg's top (0.07), settle, then slide it down.
    const double hover = 0.095 - grasp_offset_.z();
    add(3, Eigen::Vector3d(above.x(), above.y(), hover), g_hold, false, 0.3, 0.003);
    const double down = 0.03 - grasp_offset_.z();
    add(4, Eigen::Vector3d(above.x(), above.y(), down), g_hold, true, 0.1);
    add(4, Eigen::Vector3d(above.x(), above.y(), down), 1.0, false, 0.4);
    add(4, Eigen::Vector3d(above.x(), above.y(), lift), 1.0, false, 0);
  } else if (task_ == "push_wall" && object(task, "target", &goal, &gyaw)) {
    // Around the wall's near end (x = 0.30), keeping the puck on the table.
    const double z = 0.015;
    const Eigen::Vector3d corner1 = tcp_for(Eigen::Vector3d(0.235, obj.y(), 0.0), yaw);
    const Eigen::Vector3d corner2 = tcp_for(Eigen::Vector3d(0.235, goal.y(), 0.0), yaw);
    const Eigen::Vector3d at = tcp_for(Eigen::Vector3d(goal.x(), goal.y(), 0.0), yaw);
    add(3, Eigen::Vector3d(corner1.x(), corner1.y(), z), g_hold, false, 0, 0.015);
    add(3, Eigen::Vector3d(corner2.x(), corner2.y(), z), g_hold, false, 0, 0.015);
    add(3, Eigen::Vector3d(at.x(), at.y(), z), g_hold, false, 0);
    add(4, Eigen::Vector3d(at.x(), at.y(), z), 1.0, false, 0.4);
    add(4, Eigen::Vector3d(at.x(), at.y(), 0.10), 1.0, false, 0);
  } else if (task_ == "threading" && object(task, "hole", &goal, &gyaw)) {
    const double lift = 0.16;
    add(3, Eigen::Vector3d(tcp.x(), tcp.y(), lift), g_hold, false, 0, 0.02);
    // Rotate so the pin's yaw matches the slot's (both symmetric under a half turn).
    yaw = nearest(gyaw - grasp_yaw_offset_, yaw, kPi);
    const Eigen::Vector3d above = tcp_for(Eigen::Vector3d(goal.x(), goal.y(), 0.0), yaw);
    add(3, Eigen::Vector3d(above.x(), above.y(), lift) + jitter(), g_hold, false, 0, 0.02);
    const double hover = 0.085 - grasp_offset_.z();  // pin bottom 1 cm above the slot walls
    add(4, Eigen::Vector3d(above.x(), above.y(), hover), g_hold, false, 0.4, 0.002);
    const double down = 0.037 - grasp_offset_.z();
    add(4, Eigen::Vector3d(above.x(), above.y(), down), g_hold, true, 0.1);
    add(4, Eigen::Vector3d(above.x(), above.y(), down), 1.0, false, 0.4);
    add(4, Eigen::Vector3d(above.x(), above.y(), lift), 1.0, false, 0);
  }
  post_grasp_built_ = true;
}

ExpertPlan ScriptedExpert::plan(const gap::arm_state_t& state, const gap::sim_task_t& task,
                                gap::action_chunk_t* chunk) {
  if (!built_) build(state, task);
  const Eigen::Vector3d tcp(state.ee_position[0], state.ee_position[1], state.ee_position[2]);
  // Advance through reached waypoints (reference arrived, the arm followed, waits served).
  while (current_ < waypoints_.size()) {
    const Waypoint& w = waypoints_[current_];
    const double tol = w.tolerance > 0 ? w.tolerance : config_.position_tolerance;
    const bool ref_there = (ref_p_ - w.p).norm() < 1e-9 && std::abs(wrap(ref_yaw_ - w.yaw)) < 1e-9;
    if (!ref_there || (tcp - w.p).norm() > tol) break;
    if (waited_s_ + 1e-9 < w.wait_s) {
      waited_s_ += config_.dt;
      break;
    }
    waited_s_ = 0;
    ++current_;
    if (current_ == grasp_end_ && !post_grasp_built_) build_after_grasp(state, task);
  }
  ExpertPlan out;
  const bool finished = current_ >= waypoints_.size();
  const Waypoint& w = waypoints_[std::min(current_, waypoints_.size() - 1)];
  const TaskSpec* spec = find_task(task_);
  out.phase_index = w.phase;
  out.phase_name = spec != nullptr ? spec->phases[static_cast<size_t>(w.phase)] : "";
  out.finished = finished;

  // Pass-through waypoints of free-space motion have a coarse tolerance (1.5-2 cm); the
  // precise hover points before an insertion have millimetres (0.002-0.003 m).
  out.free_space = w.tolerance >= 0.01 && !finished;

  const int L = config_.horizon;
  chunk->kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  chunk->dt = config_.dt;
  chunk->horizon = L;
  chunk->num_joints = 0;
  chunk->joint_q.clear();
  chunk->position.assign(static_cast<size_t>(L), std::vector<double>(3, 0.0));
  chunk->orientation.assign(static_cast<size_t>(L), std::vector<double>(4, 0.0));
  chunk->gripper.assign(static_cast<size_t>(L), 0.0);
  // The reference eases in and out of every waypoint (a trapezoidal speed profile on each
  // straight segment, and on the yaw) so that demonstrations have no velocity steps the arm's
  // acceleration limits would have to cut, and the tool follows the chunks closely.
  // The chunk is what the reference will do over the next L steps if the arm keeps up: it
  // runs on through the waypoints that follow (serving their waits) instead of holding at the
  // current one, so each chunk agrees with the next (a time-consistent label).
  Eigen::Vector3d p = ref_p_;
  double yaw = ref_yaw_;
  double speed = ref_speed_, yaw_rate = ref_yaw_rate_;
  size_t k = std::min(current_, waypoints_.size() - 1);
  double waited = waited_s_;
  for (int i = 0; i < L; ++i) {
    const Waypoint& wk = waypoints_[k];
    const double vmax = wk.slow ? config_.slow_speed : config_.speed;
    const Eigen::Vector3d d = wk.p - p;
    const double dist = d.norm();
    const double adv = eased_step(dist, vmax, config_.acceleration, config_.dt, &speed);
    p = adv >= dist ? wk.p : Eigen::Vector3d(p + d * (adv / dist));
    const double e = wrap(wk.yaw - yaw);
    const double turn = eased_step(std::abs(e), config_.yaw_speed, config_.yaw_acceleration, config_.dt, &yaw_rate);
    yaw = turn >= std::abs(e) ? wk.yaw : yaw + std::copysign(turn, e);
    for (int c = 0; c < 3; ++c) chunk->position[static_cast<size_t>(i)][static_cast<size_t>(c)] = p[c];
    double q[4];
    tool_down_quat(yaw, q);
    for (int c = 0; c < 4; ++c) chunk->orientation[static_cast<size_t>(i)][static_cast<size_t>(c)] = q[c];
    chunk->gripper[static_cast<size_t>(i)] = wk.gripper;
    if (i == 0) {  // the reference advances by one step per plan (plans come every dt)
      ref_p_ = p;
      ref_yaw_ = std::abs(wrap(yaw - wk.yaw)) < 1e-12 ? wk.yaw : yaw;
      ref_speed_ = speed;
      ref_yaw_rate_ = yaw_rate;
      ref_g_ = wk.gripper;
    }
    // Look ahead: once there and its wait served, the next waypoint (not past the grasp
    // until the post-grasp plan exists: it depends on where the object sits in the hand).
    const bool there = (p - wk.p).norm() < 1e-9 && std::abs(wrap(yaw - wk.yaw)) < 1e-9;
    if (!there || !config_.time_consistent) continue;
    if (waited + 1e-9 < wk.wait_s) {
      waited += config_.dt;
      continue;
    }
    const size_t next = k + 1;
    if (next < waypoints_.size() && (next != grasp_end_ || post_grasp_built_)) {
      k = next;
      waited = 0;
    }
  }
  return out;
}

ExpertNode::ExpertNode(gap::LcmNode& node, const ExpertConfig& config)
    : config_(config),
      expert_(config),
      state_sub_(node, gap::channels::kArmState),
      task_sub_(node, gap::channels::kSimTask),
      chunk_pub_(node, gap::channels::kPolicyAction),
      label_pub_(node, gap::channels::kExpertAction),
      phase_pub_(node, gap::channels::kExpertPhase) {
  session_ = gap::wall_us() ^ (static_cast<int64_t>(reinterpret_cast<uintptr_t>(this)) << 8);
  task_sub_.on_message([this](const gap::sim_task_t& t) { on_task(t); });
}

void ExpertNode::on_task(const gap::sim_task_t& t) {
  const gap::arm_state_t* state = state_sub_.latest();
  if (state == nullptr) return;
  const std::string key = t.task + "/" + std::to_string(t.seed) + "/" + t.placement;
  if (key != episode_key_ || t.elapsed_s < last_elapsed_) {
    episode_key_ = key;
    if (!expert_.start(t.task, static_cast<uint64_t>(t.seed))) {
      GAP_LOG_WARN("no scripted expert for task '%s'", t.task.c_str());
      return;
    }
    episode_chunks_ = 0;
    dart_rng_.seed(static_cast<uint64_t>(t.seed) * 0xD1B54A32D192ED03ull ^ static_cast<uint64_t>(config_.noise_seed) ^
                   0xDA27ull);
    dart_offset_.setZero();
  }
  last_elapsed_ = t.elapsed_s;
  plan_ = expert_.plan(*state, t, &chunk_);
  chunk_.utime = state->utime;
  chunk_.obs_utime = state->utime;
  chunk_.session = session_;
  chunk_.source = config_.source + ":" + t.task;
  if (config_.dart_std > 0.0) {
    label_pub_.publish(&chunk_);  // the clean plan: the label
    perturb_chunk(plan_.free_space);
  }
  chunk_pub_.publish(&chunk_);
  phase_.utime = state->utime;
  phase_.task = t.task;
  phase_.phase_index = plan_.phase_index;
  phase_.phase_name = plan_.phase_name;
  phase_pub_.publish(&phase_);
  ++episode_chunks_;
  ++total_chunks_;
}

void ExpertNode::perturb_chunk(bool free_space) {
  const double a = std::exp(-config_.dt / config_.dart_tau);
  if (free_space) {
    std::normal_distribution<double> n(0.0, 1.0);
    const double g = config_.dart_std * std::sqrt(1.0 - a * a);
    const Eigen::Vector3d kick(n(dart_rng_), n(dart_rng_), 0.5 * n(dart_rng_));
    dart_offset_ = a * dart_offset_ + g * kick;
  } else {
    dart_offset_ *= 0.5;  // settle before precise waypoints: the label pulls the arm back
  }
  for (auto& p : chunk_.position)
    for (size_t k = 0; k < 3; ++k) p[k] += dart_offset_[static_cast<Eigen::Index>(k)];
}

}  // namespace gap::sim_bridge
