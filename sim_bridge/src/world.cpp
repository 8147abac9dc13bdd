#include "gap/sim_bridge/world.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>

namespace gap::sim_bridge {

std::string default_models_dir() {
  const char* env = std::getenv("GAP_SIM_MODELS");
  if (env != nullptr && env[0] != '\0') return env;
  return GAP_SIM_MODELS_DIR;
}

namespace {

struct ModelDeleter {
  void operator()(mjModel* m) const noexcept { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const noexcept { mj_deleteData(d); }
};
using ModelPtr = std::unique_ptr<mjModel, ModelDeleter>;
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

bool finite(double v) noexcept { return std::isfinite(v); }

template <class V>
bool all_finite(const V& v) noexcept {
  for (double x : v) {
    if (!finite(x)) return false;
  }
  return true;
}

double clamp_flag(double v, double lo, double hi, bool* clamped) noexcept {
  if (v < lo) {
    *clamped = true;
    return lo;
  }
  if (v > hi) {
    *clamped = true;
    return hi;
  }
  return v;
}

double dist_xy(const double* a, const double* b) noexcept { return std::hypot(a[0] - b[0], a[1] - b[1]); }

// The release rule of every task's success (docs/sim_bridge.md, "Tasks"): the geometric goal
// counts only once the gripper has let go of the object and the object has come to rest.
// Opening above which the object counts as let go: below every open width the experts use
// (1.0 at the release, push_wall's narrower 0.75 before the grasp), above every grip (the
// widest held object, the puck, keeps the fingers at ~0.55).
constexpr double kReleasedOpening = 0.7;
// [m/s] Linear speed of the object's centre of mass below which it is at rest.
constexpr double kRestSpeed = 0.02;

/// The object (body `body`) is released and at rest: gripper opening > kReleasedOpening, its
/// speed < kRestSpeed, and no active contact between it and any arm geom (bodies of the arm's
/// tree, `arm_root`, fingers and palm included). Reads d->cvel and d->contact as the last
/// mj_step1 / mj_forward left them; allocates nothing.
bool released_and_at_rest(const mjModel* m, const mjData* d, int body, int arm_root, double opening) noexcept {
  if (!(opening > kReleasedOpening)) return false;
  mjtNum vel[6];  // [angular; linear] at the centre of mass, world orientation
  mj_objectVelocity(m, d, mjOBJ_BODY, body, vel, 0);
  if (!(vel[3] * vel[3] + vel[4] * vel[4] + vel[5] * vel[5] < kRestSpeed * kRestSpeed)) return false;
  for (int i = 0; i < d->ncon; ++i) {
    const mjContact& c = d->contact[i];
    if (c.exclude != 0) continue;  // in the margin gap, not touching
    const int b1 = m->geom_bodyid[c.geom1];
    const int b2 = m->geom_bodyid[c.geom2];
    if ((b1 == body && m->body_rootid[b2] == arm_root) || (b2 == body && m->body_rootid[b1] == arm_root)) return false;
  }
  return true;
}

// Colours for the visual perturbations: chosen by seed, all clearly unlike the defaults.
constexpr float kTableColors[][3] = {{0.20f, 0.35f, 0.65f}, {0.75f, 0.75f, 0.78f}, {0.15f, 0.45f, 0.20f},
                                     {0.55f, 0.15f, 0.45f}, {0.10f, 0.10f, 0.10f}, {0.85f, 0.80f, 0.35f}};
constexpr float kObjectColors[][3] = {{0.95f, 0.55f, 0.05f}, {0.55f, 0.10f, 0.75f}, {0.05f, 0.75f, 0.75f},
                                      {0.95f, 0.95f, 0.95f}, {0.40f, 0.25f, 0.10f}, {0.95f, 0.45f, 0.70f}};
constexpr float kLightColors[][3] = {{1.0f, 0.45f, 0.45f}, {0.45f, 1.0f, 0.45f}, {0.45f, 0.55f, 1.0f},
                                     {1.0f, 0.85f, 0.35f}, {0.85f, 0.40f, 1.0f}, {0.35f, 1.0f, 1.0f}};
constexpr size_t kPaletteSize = 6;

}  // namespace

/// One loaded task scene with its index tables.
struct SimWorld::Scene {
  ModelPtr model;
  DataPtr data;
  std::array<int, kArmJoints> qadr{}, vadr{}, act{};
  std::array<int, 2> finger_qadr{}, finger_vadr{}, finger_act{};
  int tcp_site = -1;
  int arm_root = -1;                    // body_rootid of the arm (the base link under world)
  std::vector<int> reported_body;       // body ids for SIM_TASK
  std::vector<int> placed_body;         // body ids of TaskSpec::placed
  std::vector<int> placed_qadr;         // free joint qpos address, -1 for fixtures
  std::vector<double> placed_z;         // resting height of each placed body
  std::vector<int> object_geoms;        // geoms recoloured by kObjectColor
  std::vector<float> geom_rgba0, mat_rgba0, light_diffuse0;
  int table_mat = -1, table_geom = -1;
  std::vector<double> body_pos0, body_quat0;
};

/// The command being applied, in fixed storage.
struct SimWorld::Active {
  enum class Kind { kHold, kCommand, kEstop } kind = Kind::kHold;
  int8_t mode = gap::arm_command_t::MODE_POSITION;
  std::array<double, kArmJoints> q{}, dq{}, tau{}, kp{}, kd{};
  std::array<double, kArmJoints> hold_q{};
  std::array<double, kArmJoints> q_ref{};  // MODE_VELOCITY integrates dq* into this
  bool q_ref_valid = false;
  double gripper = 1.0;     // target opening
  double finger_set = 0.0;  // [m] rate-limited finger set point
  bool have_command = false;
  bool timed_out = false;
  bool estop = false;
};

SimWorld::SimWorld(const RobotModel& robot, const std::string& models_dir, const DriveParams& drive)
    : active_(std::make_unique<Active>()), drive_(drive) {
  if (robot.num_joints() != kArmJoints) {
    throw SimError("gap-sim simulates a 6-joint arm; robot '" + robot.name() + "' has " +
                   std::to_string(robot.num_joints()));
  }
  for (int i = 0; i < kArmJoints; ++i) limits_[static_cast<size_t>(i)] = robot.joint(i).limits;
  finger_max_ = 0.5 * robot.gripper().max_opening_m;
  gripper_rate_ = robot.gripper().max_rate;

  for (const TaskSpec& spec : task_specs()) {
    const std::string path = models_dir + "/" + spec.scene_file;
    char error[1024] = {0};
    ModelPtr m(mj_loadXML(path.c_str(), nullptr, error, sizeof(error)));
    if (!m) throw SimError("cannot load scene " + path + ": " + error);
    DataPtr d(mj_makeData(m.get()));
    if (!d) throw SimError("cannot allocate mjData for " + path);
    auto scene = std::make_unique<Scene>();
    auto need = [&](int id, const std::string& what) {
      if (id < 0) throw SimError(path + ": missing " + what);
      return id;
    };
    for (int i = 0; i < kArmJoints; ++i) {
      const auto& cj = robot.joint(i);
      const int j = need(mj_name2id(m.get(), mjOBJ_JOINT, cj.name.c_str()), "joint " + cj.name);
      if (m->jnt_type[j] != mjJNT_HINGE) throw SimError(path + ": joint " + cj.name + " is not a hinge");
      if (!m->jnt_limited[j] || std::abs(m->jnt_range[2 * j] - cj.limits.lower) > 1e-9 ||
          std::abs(m->jnt_range[2 * j + 1] - cj.limits.upper) > 1e-9) {
        throw SimError(path + ": joint " + cj.name + " range differs from the URDF");
      }
      scene->qadr[static_cast<size_t>(i)] = m->jnt_qposadr[j];
      scene->vadr[static_cast<size_t>(i)] = m->jnt_dofadr[j];
      scene->act[static_cast<size_t>(i)] = need(mj_name2id(m.get(), mjOBJ_ACTUATOR, cj.name.c_str()),
                                                "actuator " + cj.name);
    }
    const char* fingers[2] = {"finger_left", "finger_right"};
    for (size_t f = 0; f < 2; ++f) {
      const std::string jn = std::string(fingers[f]) + "_joint";
      const int j = need(mj_name2id(m.get(), mjOBJ_JOINT, jn.c_str()), "joint " + jn);
      scene->finger_qadr[f] = m->jnt_qposadr[j];
      scene->finger_vadr[f] = m->jnt_dofadr[j];
      scene->finger_act[f] = need(mj_name2id(m.get(), mjOBJ_ACTUATOR, fingers[f]), std::string("actuator ") + fingers[f]);
    }
    scene->tcp_site = need(mj_name2id(m.get(), mjOBJ_SITE, "tcp"), "site tcp");
    scene->arm_root = m->body_rootid[m->site_bodyid[scene->tcp_site]];
    for (const auto& b : spec.reported_bodies) {
      scene->reported_body.push_back(need(mj_name2id(m.get(), mjOBJ_BODY, b.c_str()), "body " + b));
    }
    for (const auto& p : spec.placed) {
      const int b = need(mj_name2id(m.get(), mjOBJ_BODY, p.body.c_str()), "body " + p.body);
      scene->placed_body.push_back(b);
      if (p.free) {
        const int j = m->body_jntadr[b];
        if (j < 0 || m->jnt_type[j] != mjJNT_FREE) throw SimError(path + ": body " + p.body + " needs a free joint");
        scene->placed_qadr.push_back(m->jnt_qposadr[j]);
        scene->placed_z.push_back(m->qpos0[m->jnt_qposadr[j] + 2]);
      } else {
        if (m->body_jntnum[b] != 0) throw SimError(path + ": fixture " + p.body + " must have no joint");
        scene->placed_qadr.push_back(-1);
        scene->placed_z.push_back(m->body_pos[3 * b + 2]);
      }
    }
    for (const auto& ob : spec.object_bodies) {
      const int b = need(mj_name2id(m.get(), mjOBJ_BODY, ob.c_str()), "body " + ob);
      for (int g = 0; g < m->ngeom; ++g) {
        if (m->geom_bodyid[g] == b) scene->object_geoms.push_back(g);
      }
    }
    scene->table_mat = need(mj_name2id(m.get(), mjOBJ_MATERIAL, "table"), "material table");
    scene->table_geom = need(mj_name2id(m.get(), mjOBJ_GEOM, "table"), "geom table");
    scene->geom_rgba0.assign(m->geom_rgba, m->geom_rgba + 4 * m->ngeom);
    scene->mat_rgba0.assign(m->mat_rgba, m->mat_rgba + 4 * m->nmat);
    scene->light_diffuse0.assign(m->light_diffuse, m->light_diffuse + 3 * m->nlight);
    scene->body_pos0.assign(m->body_pos, m->body_pos + 3 * m->nbody);
    scene->body_quat0.assign(m->body_quat, m->body_quat + 4 * m->nbody);
    // The actuators' ctrlrange is the URDF effort limit (the sim clamps again itself).
    for (int i = 0; i < kArmJoints; ++i) {
      const int a = scene->act[static_cast<size_t>(i)];
      m->actuator_ctrlrange[2 * a] = -limits_[static_cast<size_t>(i)].effort;
      m->actuator_ctrlrange[2 * a + 1] = limits_[static_cast<size_t>(i)].effort;
      m->actuator_ctrllimited[a] = 1;
    }
    scene->model = std::move(m);
    scene->data = std::move(d);
    scenes_.push_back(std::move(scene));
  }
  const std::vector<double>& home = robot.home();
  for (size_t i = 0; i < kArmJoints && i < home.size(); ++i) home_[i] = home[i];
  ResetRequest first;
  first.task = task_specs().front().name;
  reset(first);
}

SimWorld::~SimWorld() = default;

const mjModel_* SimWorld::model() const noexcept { return scenes_[static_cast<size_t>(task_index_)]->model.get(); }
mjData_* SimWorld::data() noexcept { return scenes_[static_cast<size_t>(task_index_)]->data.get(); }

void SimWorld::reset(const ResetRequest& request) {
  if (!request.task.empty()) {
    int index = -1;
    const auto& specs = task_specs();
    for (size_t i = 0; i < specs.size(); ++i) {
      if (specs[i].name == request.task) index = static_cast<int>(i);
    }
    if (index < 0) throw SimError("unknown task '" + request.task + "'");
    task_index_ = index;
  }
  task_ = &task_specs()[static_cast<size_t>(task_index_)];
  seed_ = request.seed;
  placement_ = request.placement;
  perturbation_ = request.perturbation;
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  mjModel* m = s.model.get();
  mjData* d = s.data.get();

  // Fixtures move in the model; restore every body first so resets do not accumulate.
  std::copy(s.body_pos0.begin(), s.body_pos0.end(), m->body_pos);
  std::copy(s.body_quat0.begin(), s.body_quat0.end(), m->body_quat);
  mj_resetData(m, d);
  const std::vector<PlanarPose> poses = sample_placement(*task_, seed_, placement_);
  for (size_t i = 0; i < poses.size(); ++i) {
    const double half = 0.5 * poses[i].yaw;
    const double quat[4] = {std::cos(half), 0.0, 0.0, std::sin(half)};
    if (s.placed_qadr[i] >= 0) {
      double* qp = d->qpos + s.placed_qadr[i];
      qp[0] = poses[i].x;
      qp[1] = poses[i].y;
      qp[2] = s.placed_z[i];
      std::copy(quat, quat + 4, qp + 3);
    } else {
      const int b = s.placed_body[i];
      m->body_pos[3 * b] = poses[i].x;
      m->body_pos[3 * b + 1] = poses[i].y;
      m->body_pos[3 * b + 2] = s.placed_z[i];
      std::copy(quat, quat + 4, m->body_quat + 4 * b);
    }
  }
  for (int i = 0; i < kArmJoints; ++i) d->qpos[s.qadr[static_cast<size_t>(i)]] = home_[static_cast<size_t>(i)];
  for (size_t f = 0; f < 2; ++f) d->qpos[s.finger_qadr[f]] = finger_max_;
  apply_perturbation();
  mj_forward(m, d);

  Active& a = *active_;
  const bool estop = a.estop;
  a = Active{};
  a.estop = estop;
  a.kind = estop ? Active::Kind::kEstop : Active::Kind::kHold;
  for (size_t i = 0; i < kArmJoints; ++i) a.hold_q[i] = home_[i];
  a.gripper = 1.0;
  a.finger_set = finger_max_;
  reset_time_us_ = time_us_;
  last_valid_us_ = time_us_;
  pending_flags_ = 0;
}

void SimWorld::apply_perturbation() noexcept {
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  mjModel* m = s.model.get();
  std::copy(s.geom_rgba0.begin(), s.geom_rgba0.end(), m->geom_rgba);
  std::copy(s.mat_rgba0.begin(), s.mat_rgba0.end(), m->mat_rgba);
  std::copy(s.light_diffuse0.begin(), s.light_diffuse0.end(), m->light_diffuse);
  const size_t pick = static_cast<size_t>(seed_ % kPaletteSize);
  switch (perturbation_) {
    case Perturbation::kTableColor:
      for (int c = 0; c < 3; ++c) m->mat_rgba[4 * s.table_mat + c] = kTableColors[pick][c];
      break;
    case Perturbation::kObjectColor:
      for (int g : s.object_geoms) {
        for (int c = 0; c < 3; ++c) m->geom_rgba[4 * g + c] = kObjectColors[pick][c];
      }
      break;
    case Perturbation::kLighting:
      for (int l = 0; l < m->nlight; ++l) {
        for (int c = 0; c < 3; ++c) m->light_diffuse[3 * l + c] = s.light_diffuse0[static_cast<size_t>(3 * l + c)] * kLightColors[pick][c] * 1.3f;
      }
      break;
    case Perturbation::kNone:
      break;
  }
}

CommandResult SimWorld::set_command(const gap::arm_command_t& c) noexcept {
  const bool sizes_ok = c.num_joints == kArmJoints && c.q.size() == kArmJoints && c.dq.size() == kArmJoints &&
                        c.tau.size() == kArmJoints && c.kp.size() == kArmJoints && c.kd.size() == kArmJoints;
  const bool mode_ok = c.mode >= gap::arm_command_t::MODE_POSITION && c.mode <= gap::arm_command_t::MODE_DAMPING;
  if (!sizes_ok || !mode_ok || !all_finite(c.q) || !all_finite(c.dq) || !all_finite(c.tau) ||
      !all_finite(c.kp) || !all_finite(c.kd) || !finite(c.gripper)) {
    note_rejected();
    return CommandResult::kRejected;
  }
  Active& a = *active_;
  bool clamped = false;
  const int8_t previous_mode = a.kind == Active::Kind::kCommand ? a.mode : int8_t{-1};
  for (size_t i = 0; i < kArmJoints; ++i) {
    const JointLimits& l = limits_[i];
    a.q[i] = clamp_flag(c.q[i], l.lower, l.upper, &clamped);
    a.dq[i] = clamp_flag(c.dq[i], -l.velocity, l.velocity, &clamped);
    a.tau[i] = clamp_flag(c.tau[i], -l.effort, l.effort, &clamped);
    a.kp[i] = clamp_flag(c.kp[i], 0.0, drive_.kp_max[i], &clamped);
    a.kd[i] = clamp_flag(c.kd[i], 0.0, drive_.kd_max[i], &clamped);
  }
  a.gripper = clamp_flag(c.gripper, 0.0, 1.0, &clamped);
  a.mode = c.mode;
  a.have_command = true;
  a.timed_out = false;
  if (a.mode != gap::arm_command_t::MODE_VELOCITY || previous_mode != gap::arm_command_t::MODE_VELOCITY) {
    a.q_ref_valid = false;
  }
  if (!a.estop) a.kind = Active::Kind::kCommand;
  last_valid_us_ = time_us_;
  last_command_seq_ = c.seq;
  if (clamped) {
    ++counters_.clamped;
    pending_flags_ |= gap::arm_state_t::FAULT_COMMAND_CLAMPED;
    return CommandResult::kClamped;
  }
  ++counters_.accepted;
  return CommandResult::kAccepted;
}

void SimWorld::note_rejected() noexcept {
  ++counters_.rejected;
  pending_flags_ |= gap::arm_state_t::FAULT_COMMAND_REJECTED;
}

void SimWorld::hold_here() noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  for (size_t i = 0; i < kArmJoints; ++i) active_->hold_q[i] = s.data->qpos[s.qadr[i]];
}

void SimWorld::set_estop(bool engaged) noexcept {
  Active& a = *active_;
  if (engaged == a.estop) return;
  a.estop = engaged;
  if (engaged) {
    hold_here();
    a.kind = Active::Kind::kEstop;
  } else {
    // After a release the arm holds where it is until a fresh command arrives.
    hold_here();
    a.kind = Active::Kind::kHold;
    a.have_command = false;
  }
}

void SimWorld::compute_controls() noexcept {
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const mjModel* m = s.model.get();
  mjData* d = s.data.get();
  Active& a = *active_;
  const double dt = m->opt.timestep;
  for (size_t i = 0; i < kArmJoints; ++i) {
    const double q = d->qpos[s.qadr[i]];
    const double v = d->qvel[s.vadr[i]];
    double tau = 0.0;
    if (a.kind != Active::Kind::kCommand) {
      tau = drive_.kp[i] * (a.hold_q[i] - q) - drive_.kd[i] * v;
    } else {
      switch (a.mode) {
        case gap::arm_command_t::MODE_POSITION:
          tau = drive_.kp[i] * (a.q[i] - q) + drive_.kd[i] * (a.dq[i] - v);
          break;
        case gap::arm_command_t::MODE_VELOCITY: {
          // A velocity servo: integrate dq* into a reference kept inside the limits.
          if (!a.q_ref_valid) a.q_ref[i] = q;
          a.q_ref[i] = std::clamp(a.q_ref[i] + a.dq[i] * dt, limits_[i].lower, limits_[i].upper);
          tau = drive_.kp[i] * (a.q_ref[i] - q) + drive_.kd[i] * (a.dq[i] - v);
          break;
        }
        case gap::arm_command_t::MODE_TORQUE:
          tau = a.tau[i];
          break;
        case gap::arm_command_t::MODE_IMPEDANCE:
          tau = a.kp[i] * (a.q[i] - q) + a.kd[i] * (a.dq[i] - v) + a.tau[i];
          break;
        default:  // MODE_DAMPING
          tau = -(a.kd[i] > 0.0 ? a.kd[i] : drive_.damping_kd[i]) * v;
          break;
      }
    }
    if (drive_.gravity_compensation) tau += d->qfrc_bias[s.vadr[i]];
    // Firmware-style guards, in every mode: (1) never faster than the velocity limit, and
    // never faster towards a position limit than half the drive's deceleration can stop
    // in the distance left (v <= sqrt(2 a d)); (2) beyond a limit only a restoring torque.
    const JointLimits& l = limits_[i];
    const double inertia = d->qM[m->dof_Madr[s.vadr[i]]];  // includes the armature
    const double decel = 0.5 * l.effort / inertia;
    const double room_up = l.upper - q, room_down = q - l.lower;
    const double v_up = room_up > 0 ? std::min(l.velocity, std::sqrt(2.0 * decel * room_up)) : 0.0;
    const double v_down = room_down > 0 ? std::min(l.velocity, std::sqrt(2.0 * decel * room_down)) : 0.0;
    const double band = 0.1 * l.velocity;  // full braking torque 10% above the bound
    if (v > v_up) tau = std::min(tau, -l.effort * std::min(1.0, (v - v_up) / band));
    if (-v > v_down) tau = std::max(tau, l.effort * std::min(1.0, (-v - v_down) / band));
    if (q > l.upper) tau = std::min(tau, drive_.kp[i] * (l.upper - q) - drive_.kd[i] * v);
    if (q < l.lower) tau = std::max(tau, drive_.kp[i] * (l.lower - q) - drive_.kd[i] * v);
    d->ctrl[s.act[i]] = std::clamp(tau, -l.effort, l.effort);
  }
  if (a.kind == Active::Kind::kCommand && a.mode == gap::arm_command_t::MODE_VELOCITY) a.q_ref_valid = true;

  // Gripper: rate-limited set point, PD per finger, force-limited (a grasp squeezes with
  // at most gripper_force).
  const double target = a.gripper * finger_max_;
  const double max_move = gripper_rate_ * finger_max_ * dt;
  a.finger_set += std::clamp(target - a.finger_set, -max_move, max_move);
  for (size_t f = 0; f < 2; ++f) {
    const double x = d->qpos[s.finger_qadr[f]];
    const double v = d->qvel[s.finger_vadr[f]];
    const double force = drive_.gripper_kp * (a.finger_set - x) - drive_.gripper_kd * v;
    d->ctrl[s.finger_act[f]] = std::clamp(force, -drive_.gripper_force, drive_.gripper_force);
  }
}

void SimWorld::step() noexcept {
  Active& a = *active_;
  if (a.kind == Active::Kind::kCommand && drive_.command_timeout_s > 0.0 &&
      static_cast<double>(time_us_ - last_valid_us_) * 1e-6 > drive_.command_timeout_s) {
    hold_here();
    a.kind = Active::Kind::kHold;
    a.timed_out = true;
    ++counters_.timeouts;
  }
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  // mj_step1 already ran for the current state (reset or the previous step), so qfrc_bias
  // belongs to it; set the controls, integrate, then compute the new state's kinematics.
  compute_controls();
  mj_step2(s.model.get(), s.data.get());
  mj_step1(s.model.get(), s.data.get());
  time_us_ += static_cast<int64_t>(std::llround(s.model->opt.timestep * 1e6));
}

std::array<double, kArmJoints> SimWorld::arm_q() const noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  std::array<double, kArmJoints> q{};
  for (size_t i = 0; i < kArmJoints; ++i) q[i] = s.data->qpos[s.qadr[i]];
  return q;
}

double SimWorld::gripper_opening() const noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const double mean = 0.5 * (s.data->qpos[s.finger_qadr[0]] + s.data->qpos[s.finger_qadr[1]]);
  return std::clamp(mean / finger_max_, 0.0, 1.0);
}

double SimWorld::elapsed_s() const noexcept { return static_cast<double>(time_us_ - reset_time_us_) * 1e-6; }

void SimWorld::fill_arm_state(gap::arm_state_t* st) noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const mjData* d = s.data.get();
  st->utime = time_us_;
  st->command_seq = last_command_seq_;
  st->num_joints = kArmJoints;
  if (st->q.size() != kArmJoints) {  // first fill only
    st->q.resize(kArmJoints);
    st->dq.resize(kArmJoints);
    st->tau.resize(kArmJoints);
  }
  int32_t flags = pending_flags_;
  for (size_t i = 0; i < kArmJoints; ++i) {
    const double q = d->qpos[s.qadr[i]];
    st->q[i] = q;
    st->dq[i] = d->qvel[s.vadr[i]];
    st->tau[i] = d->ctrl[s.act[i]];
    if (q <= limits_[i].lower + 1e-3 || q >= limits_[i].upper - 1e-3) flags |= gap::arm_state_t::FAULT_JOINT_LIMIT;
  }
  const double* p = d->site_xpos + 3 * s.tcp_site;
  for (int k = 0; k < 3; ++k) st->ee_position[k] = p[k];
  mju_mat2Quat(st->ee_orientation, d->site_xmat + 9 * s.tcp_site);
  st->gripper = gripper_opening();
  if (active_->timed_out) flags |= gap::arm_state_t::FAULT_COMMAND_TIMEOUT;
  if (active_->estop) flags |= gap::arm_state_t::FAULT_ESTOP;
  st->fault_flags = flags;
  pending_flags_ = 0;
}

void SimWorld::fill_sim_task(gap::sim_task_t* t) noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const mjData* d = s.data.get();
  t->utime = time_us_;
  t->task = task_->name;  // same length as last time: reuses the capacity
  t->seed = static_cast<int64_t>(seed_);
  t->placement = placement_name(placement_);
  t->elapsed_s = elapsed_s();
  t->time_limit_s = task_->time_limit_s;
  t->success = success();
  const size_t n = s.reported_body.size();
  t->num_objects = static_cast<int32_t>(n);
  if (t->object_name.size() != n) {  // only when the task changed
    t->object_name.resize(n);
    t->object_position.assign(n, std::vector<double>(3, 0.0));
    t->object_orientation.assign(n, std::vector<double>(4, 0.0));
  }
  for (size_t i = 0; i < n; ++i) {
    const int b = s.reported_body[i];
    t->object_name[i] = task_->reported_bodies[i];
    for (int k = 0; k < 3; ++k) t->object_position[i][k] = d->xpos[3 * b + k];
    for (int k = 0; k < 4; ++k) t->object_orientation[i][k] = d->xquat[4 * b + k];
  }
}

bool SimWorld::success() const noexcept { return goal_reached() && object_released_at_rest(); }

bool SimWorld::object_released_at_rest() const noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  return released_and_at_rest(s.model.get(), s.data.get(), s.reported_body[0], s.arm_root, gripper_opening());
}

bool SimWorld::goal_reached() const noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const mjData* d = s.data.get();
  auto pos = [&](size_t i) { return d->xpos + 3 * s.reported_body[i]; };
  auto upright = [&](size_t i) {  // body z axis vs world z: xmat[8] = cos(tilt)
    return d->xmat[9 * s.reported_body[i] + 8] > std::cos(20.0 * M_PI / 180.0);
  };
  // Reported body 0 is the manipulated object in every task.
  const std::string& name = task_->name;
  if (name == "pick_place") {  // cylinder, target: inside the circle, on the table
    return dist_xy(pos(0), pos(1)) < 0.04 && pos(0)[2] < 0.04;
  }
  if (name == "assembly") {  // nut, peg: the ring around the peg, lowered onto its base
    return dist_xy(pos(0), pos(1)) < 0.012 && pos(0)[2] < 0.045;
  }
  if (name == "push_wall") {  // puck, wall, target: on the table inside the target circle
    return dist_xy(pos(0), pos(2)) < 0.04 && pos(0)[2] < 0.03;
  }
  if (name == "stack") {  // red_cube, green_cube: red on green
    const double dz = pos(0)[2] - pos(1)[2];
    return dist_xy(pos(0), pos(1)) < 0.02 && std::abs(dz - 0.045) < 0.008;
  }
  if (name == "threading") {  // pin, hole: upright in the slot, pushed down to the table
    return dist_xy(pos(0), pos(1)) < 0.008 && pos(0)[2] < 0.045 && upright(0);
  }
  return false;
}

void SimWorld::set_arm_q(const std::array<double, kArmJoints>& q, double gripper_opening) noexcept {
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  mjData* d = s.data.get();
  for (size_t i = 0; i < kArmJoints; ++i) {
    d->qpos[s.qadr[i]] = q[i];
    d->qvel[s.vadr[i]] = 0.0;
  }
  for (size_t f = 0; f < 2; ++f) {
    d->qpos[s.finger_qadr[f]] = std::clamp(gripper_opening, 0.0, 1.0) * finger_max_;
    d->qvel[s.finger_vadr[f]] = 0.0;
  }
  active_->finger_set = std::clamp(gripper_opening, 0.0, 1.0) * finger_max_;
  active_->gripper = std::clamp(gripper_opening, 0.0, 1.0);
  hold_here();
  mj_forward(s.model.get(), d);
}

void SimWorld::set_body_pose(const std::string& body, const std::array<double, 3>& position,
                             const std::array<double, 4>& quat_wxyz) {
  Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  mjModel* m = s.model.get();
  mjData* d = s.data.get();
  const int b = mj_name2id(m, mjOBJ_BODY, body.c_str());
  if (b < 0) throw SimError("no body '" + body + "' in task " + task_->name);
  const int j = m->body_jntadr[b];
  if (j >= 0 && m->jnt_type[j] == mjJNT_FREE) {
    double* qp = d->qpos + m->jnt_qposadr[j];
    std::copy(position.begin(), position.end(), qp);
    std::copy(quat_wxyz.begin(), quat_wxyz.end(), qp + 3);
    for (int k = 0; k < 6; ++k) d->qvel[m->jnt_dofadr[j] + k] = 0.0;
  } else if (m->body_jntnum[b] == 0) {
    std::copy(position.begin(), position.end(), m->body_pos + 3 * b);
    std::copy(quat_wxyz.begin(), quat_wxyz.end(), m->body_quat + 4 * b);
  } else {
    throw SimError("body '" + body + "' is neither free nor fixed");
  }
  mj_forward(m, d);
}

void SimWorld::body_pose(const std::string& body, std::array<double, 3>* position,
                         std::array<double, 4>* quat_wxyz) const {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  const int b = mj_name2id(s.model.get(), mjOBJ_BODY, body.c_str());
  if (b < 0) throw SimError("no body '" + body + "' in task " + task_->name);
  for (size_t k = 0; k < 3; ++k) (*position)[k] = s.data->xpos[3 * b + static_cast<int>(k)];
  for (size_t k = 0; k < 4; ++k) (*quat_wxyz)[k] = s.data->xquat[4 * b + static_cast<int>(k)];
}

void SimWorld::tcp_pose(std::array<double, 3>* position, std::array<double, 9>* rotation) const noexcept {
  const Scene& s = *scenes_[static_cast<size_t>(task_index_)];
  for (size_t k = 0; k < 3; ++k) (*position)[k] = s.data->site_xpos[3 * s.tcp_site + static_cast<int>(k)];
  for (size_t k = 0; k < 9; ++k) (*rotation)[k] = s.data->site_xmat[9 * s.tcp_site + static_cast<int>(k)];
}

}  // namespace gap::sim_bridge
