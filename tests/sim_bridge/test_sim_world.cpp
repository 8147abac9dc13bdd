// SimWorld without LCM: URDF/MJCF agreement, drive modes, limits, bad commands, tasks.
#include <catch2/catch.hpp>

#include <mujoco/mujoco.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "gap/common/kinematics.hpp"
#include "sim_test_util.hpp"

using gap::arm_command_t;
using gap::arm_state_t;
using gap::sim_bridge::SimWorld;

namespace {

SimWorld& shared_world() {
  static const gap::RobotModel model = gap::sim_bridge::testing::robot();
  static SimWorld world(model, gap::sim_bridge::testing::config().models_dir);
  return world;
}

gap::sim_bridge::ResetRequest request(const std::string& task, uint64_t seed = 0,
                               gap::sim_bridge::Placement placement = gap::sim_bridge::Placement::kInDistribution) {
  gap::sim_bridge::ResetRequest r;
  r.task = task;
  r.seed = seed;
  r.placement = placement;
  return r;
}

}  // namespace

TEST_CASE("MJCF arm agrees with the URDF: tcp pose for random configurations in every scene") {
  const gap::RobotModel model = gap::sim_bridge::testing::robot();
  const gap::Kinematics kin(model);
  SimWorld& world = shared_world();
  std::mt19937_64 rng(7);
  for (const auto& task : gap::sim_bridge::task_specs()) {
    world.reset(request(task.name));
    double worst_p = 0, worst_r = 0;
    for (int n = 0; n < 300; ++n) {
      std::array<double, 6> q{};
      gap::JointVector qv(6);
      for (int i = 0; i < 6; ++i) {
        const auto& l = model.joint(i).limits;
        q[static_cast<size_t>(i)] = std::uniform_real_distribution<double>(l.lower, l.upper)(rng);
        qv[i] = q[static_cast<size_t>(i)];
      }
      world.set_arm_q(q, 0.5);
      std::array<double, 3> p{};
      std::array<double, 9> r{};
      world.tcp_pose(&p, &r);
      const Eigen::Isometry3d fk = kin.forward(qv);
      for (int k = 0; k < 3; ++k) worst_p = std::max(worst_p, std::abs(fk.translation()[k] - p[static_cast<size_t>(k)]));
      Eigen::Matrix3d rm;
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) rm(a, b) = r[static_cast<size_t>(3 * a + b)];
      worst_r = std::max(worst_r, gap::rotation_log(fk.linear().transpose() * rm).norm());
    }
    INFO(task.name << ": worst position error " << worst_p << " m, rotation " << worst_r << " rad");
    CHECK(worst_p < 1e-6);
    CHECK(worst_r < 1e-6);
  }
  // The documented zero configuration: tcp at (0.30, 0, 0.35), tool pointing down.
  world.reset(request("pick_place"));
  world.set_arm_q({0, 0, 0, 0, 0, 0}, 1.0);
  std::array<double, 3> p{};
  std::array<double, 9> r{};
  world.tcp_pose(&p, &r);
  CHECK(p[0] == Approx(0.30).margin(1e-9));
  CHECK(p[2] == Approx(0.35).margin(1e-9));
  CHECK(r[8] == Approx(-1.0).margin(1e-9));
}

TEST_CASE("ARM_STATE reports q, the tcp pose from MuJoCo and the gripper opening") {
  SimWorld& world = shared_world();
  world.reset(request("pick_place"));
  arm_state_t st{};
  world.fill_arm_state(&st);
  REQUIRE(st.num_joints == 6);
  REQUIRE(st.q.size() == 6);
  CHECK(st.gripper == Approx(1.0));
  CHECK(st.command_seq == world.last_command_seq());
  const double n = std::sqrt(st.ee_orientation[0] * st.ee_orientation[0] + st.ee_orientation[1] * st.ee_orientation[1] +
                             st.ee_orientation[2] * st.ee_orientation[2] + st.ee_orientation[3] * st.ee_orientation[3]);
  CHECK(n == Approx(1.0).margin(1e-12));
  CHECK(st.ee_position[0] == Approx(0.30).margin(1e-6));
}

TEST_CASE("position mode tracks a target and the gripper closes at its rate limit") {
  SimWorld& world = shared_world();
  world.reset(request("pick_place"));
  const std::array<double, 6> target{0.3, 0.4, -0.5, 0.2, 0.6, -0.4};
  auto c = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, target, 0.0);
  for (int k = 0; k < 1500; ++k) {
    c.seq = k;
    REQUIRE(world.set_command(c) == gap::sim_bridge::CommandResult::kAccepted);
    world.step();
    if (k == 200) CHECK(world.gripper_opening() == Approx(1.0 - 2.0 * 0.2).margin(0.05));  // 2 /s
  }
  const auto q = world.arm_q();
  for (size_t i = 0; i < 6; ++i) CHECK(q[i] == Approx(target[i]).margin(2e-3));
  CHECK(world.gripper_opening() < 0.02);
}

TEST_CASE("velocity, torque, impedance and damping modes behave as specified") {
  SimWorld& world = shared_world();
  SECTION("velocity: tracks dq") {
    world.reset(request("pick_place"));
    auto c = gap::sim_bridge::testing::command(arm_command_t::MODE_VELOCITY);
    c.dq = {0.5, 0, 0, 0, 0, -0.5};
    for (int k = 0; k < 1000; ++k) {
      world.set_command(c);
      world.step();
    }
    const auto q = world.arm_q();
    CHECK(q[0] == Approx(0.5).margin(0.02));
    CHECK(q[5] == Approx(-0.5).margin(0.02));
    CHECK(q[1] == Approx(0.0).margin(0.01));
  }
  SECTION("torque: zero torque with gravity compensation keeps the arm (nearly) still") {
    world.reset(request("pick_place"));
    auto c = gap::sim_bridge::testing::command(arm_command_t::MODE_TORQUE);
    for (int k = 0; k < 500; ++k) {
      world.set_command(c);
      world.step();
    }
    for (double v : world.arm_q()) CHECK(std::abs(v) < 0.02);
    c.tau = {2.0, 0, 0, 0, 0, 0};
    for (int k = 0; k < 300; ++k) {
      world.set_command(c);
      world.step();
    }
    CHECK(world.arm_q()[0] > 0.05);
  }
  SECTION("impedance: tau = kp (q* - q) + kd (dq* - dq) + tau_ff") {
    world.reset(request("pick_place"));
    auto c = gap::sim_bridge::testing::command(arm_command_t::MODE_IMPEDANCE, {0.2, -0.2, 0.3, 0, 0, 0.5});
    c.kp = {300, 300, 200, 50, 50, 30};
    c.kd = {30, 30, 20, 4, 4, 3};
    for (int k = 0; k < 2000; ++k) {
      world.set_command(c);
      world.step();
    }
    const auto q = world.arm_q();
    CHECK(q[0] == Approx(0.2).margin(5e-3));
    CHECK(q[2] == Approx(0.3).margin(5e-3));
    CHECK(q[5] == Approx(0.5).margin(5e-3));
  }
  SECTION("damping: brings a moving arm to rest") {
    world.reset(request("pick_place"));
    auto v = gap::sim_bridge::testing::command(arm_command_t::MODE_VELOCITY);
    v.dq = {1.0, 0, 0, 0, 0, 0};
    for (int k = 0; k < 200; ++k) {
      world.set_command(v);
      world.step();
    }
    auto d = gap::sim_bridge::testing::command(arm_command_t::MODE_DAMPING);
    for (int k = 0; k < 1500; ++k) {
      world.set_command(d);
      world.step();
    }
    arm_state_t st{};
    world.fill_arm_state(&st);
    for (double dq : st.dq) CHECK(std::abs(dq) < 1e-2);
  }
}

TEST_CASE("bad commands are rejected or clamped, flagged, and never move the arm past its limits") {
  const gap::RobotModel model = gap::sim_bridge::testing::robot();
  SimWorld& world = shared_world();
  world.reset(request("pick_place"));
  arm_state_t st{};
  const std::array<double, 6> good_q{0.1, 0.2, 0.3, 0.0, 0.2, 0.1};
  auto good = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, good_q);
  good.seq = 41;
  REQUIRE(world.set_command(good) == gap::sim_bridge::CommandResult::kAccepted);
  world.step();
  world.fill_arm_state(&st);
  CHECK(st.fault_flags == 0);
  CHECK(st.command_seq == 41);

  SECTION("NaN / Inf / wrong size / unknown mode: rejected, previous command held") {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::vector<arm_command_t> bad;
    auto c = good;
    c.q[2] = nan;
    bad.push_back(c);
    c = good;
    c.gripper = std::numeric_limits<double>::infinity();
    bad.push_back(c);
    c = good;
    c.kd[0] = -std::numeric_limits<double>::infinity();
    bad.push_back(c);
    c = good;
    c.num_joints = 5;
    c.q.resize(5);
    bad.push_back(c);
    c = good;
    c.tau.resize(7);
    bad.push_back(c);
    c = good;
    c.mode = 9;
    bad.push_back(c);
    const auto before = world.counters().rejected;
    for (auto& b : bad) {
      b.seq = 99;
      CHECK(world.set_command(b) == gap::sim_bridge::CommandResult::kRejected);
      world.step();
      world.fill_arm_state(&st);
      CHECK((st.fault_flags & arm_state_t::FAULT_COMMAND_REJECTED) != 0);
      CHECK(st.command_seq == 41);
    }
    CHECK(world.counters().rejected == before + bad.size());
    // A world without the command timeout: rejected commands leave the last valid one active.
    gap::sim_bridge::DriveParams no_timeout;
    no_timeout.command_timeout_s = 0.0;
    SimWorld w2(model, gap::sim_bridge::testing::config().models_dir, no_timeout);
    REQUIRE(w2.set_command(good) == gap::sim_bridge::CommandResult::kAccepted);
    for (int k = 0; k < 1500; ++k) {
      CHECK(w2.set_command(bad[static_cast<size_t>(k) % bad.size()]) == gap::sim_bridge::CommandResult::kRejected);
      w2.step();
    }
    const auto q = w2.arm_q();
    for (size_t i = 0; i < 6; ++i) CHECK(q[i] == Approx(good_q[i]).margin(3e-3));
  }

  SECTION("out-of-limit values are clamped and flagged; the arm stays within limits in every mode") {
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> huge(-50.0, 50.0);
    double worst_violation = 0.0;
    uint64_t clamped = 0;
    for (int8_t mode = 0; mode <= 4; ++mode) {
      world.reset(request("pick_place"));
      for (int k = 0; k < 3000; ++k) {
        auto c = gap::sim_bridge::testing::command(mode);
        for (size_t i = 0; i < 6; ++i) {
          // Drive hard towards alternating limits (changes every 0.5 s).
          const double sign = ((k / 500) % 2 == 0) ? 1.0 : -1.0;
          c.q[i] = sign * 10.0;
          c.dq[i] = sign * 20.0;
          c.tau[i] = sign * 500.0;
          c.kp[i] = std::abs(huge(rng)) * 100.0;
          c.kd[i] = huge(rng);
        }
        c.gripper = huge(rng);
        if (world.set_command(c) == gap::sim_bridge::CommandResult::kClamped) ++clamped;
        world.step();
        world.fill_arm_state(&st);
        CHECK((st.fault_flags & arm_state_t::FAULT_COMMAND_CLAMPED) != 0);
        for (int i = 0; i < 6; ++i) {
          const auto& l = model.joint(i).limits;
          worst_violation = std::max({worst_violation, l.lower - st.q[static_cast<size_t>(i)],
                                      st.q[static_cast<size_t>(i)] - l.upper});
        }
        CHECK(st.gripper >= 0.0);
        CHECK(st.gripper <= 1.0);
      }
    }
    INFO("worst excursion past a limit: " << worst_violation << " rad");
    // MuJoCo's limit constraint is stiff but soft: allow 1 mrad of penetration at most.
    CHECK(worst_violation < 1e-3);
    CHECK(clamped == 5 * 3000);
  }

  SECTION("no command for longer than the timeout: hold position, FAULT_COMMAND_TIMEOUT") {
    auto v = gap::sim_bridge::testing::command(arm_command_t::MODE_VELOCITY);
    v.dq = {0.5, 0, 0, 0, 0, 0};
    world.set_command(v);
    for (int k = 0; k < 300; ++k) world.step();
    world.fill_arm_state(&st);
    CHECK((st.fault_flags & arm_state_t::FAULT_COMMAND_TIMEOUT) != 0);
    const double q_then = world.arm_q()[0];
    for (int k = 0; k < 500; ++k) world.step();
    CHECK(world.arm_q()[0] == Approx(q_then).margin(0.03));
  }
}

TEST_CASE("e-stop holds the arm and is flagged until released") {
  SimWorld& world = shared_world();
  world.reset(request("pick_place"));
  auto v = gap::sim_bridge::testing::command(arm_command_t::MODE_VELOCITY);
  v.dq = {0.5, 0, 0, 0, 0, 0};
  world.set_estop(true);
  for (int k = 0; k < 500; ++k) {
    world.set_command(v);
    world.step();
  }
  arm_state_t st{};
  world.fill_arm_state(&st);
  CHECK((st.fault_flags & arm_state_t::FAULT_ESTOP) != 0);
  CHECK(std::abs(world.arm_q()[0]) < 1e-3);
  world.set_estop(false);
  for (int k = 0; k < 200; ++k) {
    world.set_command(v);
    world.step();
  }
  world.fill_arm_state(&st);
  CHECK((st.fault_flags & arm_state_t::FAULT_ESTOP) == 0);
  CHECK(world.arm_q()[0] > 0.05);
}

TEST_CASE("placement: ID samples inside the ID region, OOD samples outside it, deterministic") {
  for (const auto& task : gap::sim_bridge::task_specs()) {
    for (uint64_t seed = 0; seed < 500; ++seed) {
      const auto id = gap::sim_bridge::sample_placement(task, seed, gap::sim_bridge::Placement::kInDistribution);
      const auto ood = gap::sim_bridge::sample_placement(task, seed, gap::sim_bridge::Placement::kOutOfDistribution);
      REQUIRE(id.size() == task.placed.size());
      for (size_t i = 0; i < id.size(); ++i) {
        const auto& pb = task.placed[i];
        CHECK(pb.id.contains(id[i].x, id[i].y));
        CHECK(id[i].yaw >= pb.id.yaw_min);
        CHECK(id[i].yaw <= pb.id.yaw_max);
        CHECK_FALSE(pb.id.contains(ood[i].x, ood[i].y));
        CHECK(pb.ood_outer.contains(ood[i].x, ood[i].y));
        // Everything stays within the arm's comfortable reach.
        CHECK(std::hypot(ood[i].x, ood[i].y) < 0.56);
      }
      const auto again = gap::sim_bridge::sample_placement(task, seed, gap::sim_bridge::Placement::kInDistribution);
      for (size_t i = 0; i < id.size(); ++i) CHECK(again[i].x == id[i].x);
    }
  }
  // Different seeds give different placements.
  const auto& t = gap::sim_bridge::task_specs().front();
  CHECK(gap::sim_bridge::sample_placement(t, 1, gap::sim_bridge::Placement::kInDistribution)[0].x !=
        gap::sim_bridge::sample_placement(t, 2, gap::sim_bridge::Placement::kInDistribution)[0].x);
}

TEST_CASE("reset places the task's bodies where the sampler says and objects rest") {
  SimWorld& world = shared_world();
  for (const auto& task : gap::sim_bridge::task_specs()) {
    world.reset(request(task.name, 11));
    const auto poses = gap::sim_bridge::sample_placement(task, 11, gap::sim_bridge::Placement::kInDistribution);
    for (size_t i = 0; i < poses.size(); ++i) {
      std::array<double, 3> p{};
      std::array<double, 4> q{};
      world.body_pose(task.placed[i].body, &p, &q);
      CHECK(p[0] == Approx(poses[i].x).margin(1e-9));
      CHECK(p[1] == Approx(poses[i].y).margin(1e-9));
    }
    CHECK_FALSE(world.success());
    for (int k = 0; k < 500; ++k) world.step();  // hold: nothing falls over or flies away
    for (size_t i = 0; i < poses.size(); ++i) {
      std::array<double, 3> p{};
      std::array<double, 4> q{};
      world.body_pose(task.placed[i].body, &p, &q);
      CHECK(p[0] == Approx(poses[i].x).margin(2e-3));
      CHECK(p[1] == Approx(poses[i].y).margin(2e-3));
    }
    CHECK_FALSE(world.success());
    CHECK(world.elapsed_s() == Approx(0.5));
  }
}

namespace {
std::array<double, 4> yaw_quat(double yaw) { return {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)}; }
std::array<double, 3> pos_of(SimWorld& w, const std::string& body) {
  std::array<double, 3> p{};
  std::array<double, 4> q{};
  w.body_pose(body, &p, &q);
  return p;
}
}  // namespace

TEST_CASE("success predicates on hand-placed states") {
  SimWorld& w = shared_world();
  SECTION("pick_place") {
    w.reset(request("pick_place", 3));
    const auto t = pos_of(w, "target");
    w.set_body_pose("cylinder", {t[0] + 0.01, t[1] - 0.01, 0.03}, yaw_quat(0));
    CHECK(w.success());
    w.set_body_pose("cylinder", {t[0] + 0.06, t[1], 0.03}, yaw_quat(0));
    CHECK_FALSE(w.success());
    w.set_body_pose("cylinder", {t[0], t[1], 0.10}, yaw_quat(0));  // held above: not placed
    CHECK_FALSE(w.success());
  }
  SECTION("assembly") {
    w.reset(request("assembly", 3));
    const auto p = pos_of(w, "peg");
    w.set_body_pose("nut", {p[0] + 0.004, p[1], 0.02}, yaw_quat(0));
    CHECK(w.success());
    w.set_body_pose("nut", {p[0], p[1], 0.09}, yaw_quat(0));  // above the peg
    CHECK_FALSE(w.success());
    w.set_body_pose("nut", {p[0] + 0.05, p[1], 0.01}, yaw_quat(0));
    CHECK_FALSE(w.success());
  }
  SECTION("push_wall") {
    w.reset(request("push_wall", 3));
    const auto t = pos_of(w, "target");
    w.set_body_pose("puck", {t[0] - 0.02, t[1] + 0.01, 0.015}, yaw_quat(0.3));
    CHECK(w.success());
    w.set_body_pose("puck", {t[0], -0.14, 0.015}, yaw_quat(0));  // the wrong side of the wall
    CHECK_FALSE(w.success());
  }
  SECTION("stack") {
    w.reset(request("stack", 3));
    const auto g = pos_of(w, "green_cube");
    w.set_body_pose("red_cube", {g[0] + 0.005, g[1], g[2] + 0.045}, yaw_quat(0.1));
    CHECK(w.success());
    w.set_arm_q(w.arm_q(), 0.3);  // still gripping
    CHECK_FALSE(w.success());
    w.set_arm_q(w.arm_q(), 1.0);
    w.set_body_pose("red_cube", {g[0] + 0.06, g[1], 0.02}, yaw_quat(0));
    CHECK_FALSE(w.success());
  }
  SECTION("threading") {
    w.reset(request("threading", 3));
    std::array<double, 3> h{};
    std::array<double, 4> hq{};
    w.body_pose("hole", &h, &hq);
    w.set_body_pose("pin", {h[0] + 0.002, h[1], 0.035}, hq);
    CHECK(w.success());
    w.set_body_pose("pin", {h[0], h[1], 0.08}, hq);  // resting on top of the slot walls
    CHECK_FALSE(w.success());
    w.set_body_pose("pin", {h[0] + 0.1, h[1], 0.035}, hq);
    CHECK_FALSE(w.success());
  }
}

TEST_CASE("visual perturbations change colours and are undone by the next reset") {
  SimWorld& w = shared_world();
  auto r = request("stack", 2);
  w.reset(r);
  const auto* m = w.model();
  (void)m;
  r.perturbation = gap::sim_bridge::Perturbation::kTableColor;
  w.reset(r);  // must not throw; colours are checked in the camera test
  r.perturbation = gap::sim_bridge::Perturbation::kLighting;
  w.reset(r);
  r.perturbation = gap::sim_bridge::Perturbation::kObjectColor;
  w.reset(r);
  CHECK(w.perturbation() == gap::sim_bridge::Perturbation::kObjectColor);
  CHECK_THROWS_AS(w.reset(request("no_such_task")), gap::sim_bridge::SimError);
}

namespace {
// Arm configuration with the tcp at `p` and the tool pointing down at `yaw` (the experts'
// tool orientation; the fingers then close along (sin yaw, -cos yaw, 0)): damped least
// squares on gap::Kinematics (the URDF, equal to the MJCF) from the zero configuration.
std::array<double, 6> tool_down_ik(const Eigen::Vector3d& p, double yaw) {
  static const gap::RobotModel model = gap::sim_bridge::testing::robot();
  const gap::Kinematics kin(model);
  const Eigen::Matrix3d goal =
      Eigen::Quaterniond(0.0, std::cos(0.5 * yaw), std::sin(0.5 * yaw), 0.0).toRotationMatrix();
  gap::JointVector q = gap::JointVector::Zero(6);
  Eigen::Matrix<double, 6, 1> e = Eigen::Matrix<double, 6, 1>::Ones();
  for (int it = 0; it < 200 && e.norm() > 1e-10; ++it) {
    gap::Jacobian jac(6, 6);
    Eigen::Isometry3d tip;
    kin.jacobian(q, &jac, &tip);
    e.head<3>() = p - tip.translation();
    e.tail<3>() = gap::rotation_log(goal * tip.linear().transpose());
    const Eigen::Matrix<double, 6, 6> j = jac;
    const Eigen::Matrix<double, 6, 6> jjt = j * j.transpose() + 1e-6 * Eigen::Matrix<double, 6, 6>::Identity();
    q += j.transpose() * jjt.ldlt().solve(e);
  }
  REQUIRE(e.norm() < 1e-8);
  std::array<double, 6> out{};
  for (size_t i = 0; i < 6; ++i) {
    out[i] = q[static_cast<Eigen::Index>(i)];
    const auto& l = model.joint(static_cast<int>(i)).limits;
    REQUIRE(out[i] > l.lower);
    REQUIRE(out[i] < l.upper);
  }
  return out;
}

double yaw_of(const std::array<double, 4>& q) { return 2.0 * std::atan2(q[3], q[0]); }

// Hold the arm at q (position mode, a fresh command every tick) with the gripper target g.
void hold_for(SimWorld& w, const std::array<double, 6>& q, double g, int ticks) {
  auto c = gap::sim_bridge::testing::command(arm_command_t::MODE_POSITION, q, g);
  for (int k = 0; k < ticks; ++k) {
    c.seq = k;
    w.set_command(c);
    w.step();
  }
}

double object_speed(SimWorld& w) {
  const mjModel* m = w.model();
  const mjData* d = w.data();
  const int b = mj_name2id(m, mjOBJ_BODY, w.task().reported_bodies[0].c_str());
  mjtNum v[6];
  mj_objectVelocity(m, d, mjOBJ_BODY, b, v, 0);
  return std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5]);
}
}  // namespace

TEST_CASE("success needs the object released and at rest: not while held, not while moving") {
  SimWorld& w = shared_world();
  struct Case {
    std::string task;
    std::array<double, 3> object;  // the object's success position
    std::array<double, 4> quat;
    Eigen::Vector3d tcp;           // grasp point (tool down)
    double yaw;                    // tool yaw: the fingers close across the object
  };
  std::vector<Case> cases;
  {
    w.reset(request("pick_place", 3));
    const auto t = pos_of(w, "target");
    cases.push_back({"pick_place", {t[0], t[1], 0.03}, yaw_quat(0), {t[0], t[1], 0.02}, 0.0});
  }
  {
    w.reset(request("assembly", 3));
    const auto p = pos_of(w, "peg");  // the ring's walls rest on the base plate, z = 0.025
    cases.push_back({"assembly", {p[0], p[1], 0.026}, yaw_quat(0), {p[0] - 0.056, p[1], 0.024}, 0.0});
  }
  {
    w.reset(request("push_wall", 3));
    const auto t = pos_of(w, "target");
    cases.push_back({"push_wall", {t[0], t[1], 0.015}, yaw_quat(0), {t[0], t[1], 0.012}, 0.0});
  }
  {
    w.reset(request("stack", 3));
    const auto g = pos_of(w, "green_cube");
    cases.push_back({"stack", {g[0], g[1], g[2] + 0.045}, yaw_quat(0), {g[0], g[1], g[2] + 0.04}, 0.0});
  }
  {
    w.reset(request("threading", 3));
    std::array<double, 3> h{};
    std::array<double, 4> hq{};
    w.body_pose("hole", &h, &hq);  // finger tips above the slot walls (0.04), on the pin's top
    cases.push_back({"threading", {h[0], h[1], 0.035}, hq, {h[0], h[1], 0.06}, yaw_of(hq)});
  }
  for (const Case& c : cases) {
    INFO(c.task);
    w.reset(request(c.task, 3));
    const std::string& object = w.task().reported_bodies[0];
    const auto q = tool_down_ik(c.tcp, c.yaw);
    w.set_arm_q(q, 1.0);
    w.set_body_pose(object, c.object, c.quat);
    hold_for(w, q, 1.0, 300);  // open fingers around the object, which settles
    CHECK(w.goal_reached());
    CHECK(w.success());

    // Closed around it: the goal holds, success does not.
    hold_for(w, q, 0.0, 400);
    CHECK(w.gripper_opening() < 0.7);
    CHECK(w.gripper_opening() > 0.1);  // stopped by the object
    CHECK(w.goal_reached());
    CHECK_FALSE(w.object_released_at_rest());
    CHECK_FALSE(w.success());

    // Opened and settled: success.
    hold_for(w, q, 1.0, 500);
    CHECK(w.gripper_opening() > 0.95);
    CHECK(w.goal_reached());
    CHECK(w.success());

    // Dropped from 6 mm: inside the goal but falling, so not yet; at rest again, success.
    const auto p = pos_of(w, object);
    w.set_body_pose(object, {p[0], p[1], p[2] + 0.006}, c.quat);
    hold_for(w, q, 1.0, 20);
    CHECK(object_speed(w) > 0.1);
    CHECK(w.goal_reached());
    CHECK_FALSE(w.success());
    hold_for(w, q, 1.0, 1000);
    CHECK(object_speed(w) < 0.02);
    CHECK(w.success());

    // Sliding at 5 cm/s (set directly): not at rest.
    mjData* d = w.data();
    const mjModel* m = w.model();
    const int b = mj_name2id(m, mjOBJ_BODY, object.c_str());
    d->qvel[m->jnt_dofadr[m->body_jntadr[b]]] = 0.05;
    mj_forward(m, d);
    CHECK(w.goal_reached());
    CHECK_FALSE(w.success());
  }
}

TEST_CASE("success is false while a finger touches the object, even with the gripper open") {
  SimWorld& w = shared_world();
  w.reset(request("pick_place", 3));
  const auto t = pos_of(w, "target");
  const auto q = tool_down_ik({t[0], t[1], 0.02}, 0.0);
  // Opening 0.75: the fingers' inner faces at y = +-0.03 from the tcp (yaw 0: along world y).
  // The cylinder (r 0.02) 0.0105 off centre along y overlaps one finger by 0.5 mm, at rest.
  w.set_arm_q(q, 0.75);
  w.set_body_pose("cylinder", {t[0], t[1] + 0.0105, 0.03}, yaw_quat(0));
  CHECK(w.gripper_opening() > 0.7);
  CHECK(w.goal_reached());
  CHECK_FALSE(w.success());
  w.set_body_pose("cylinder", {t[0], t[1] + 0.005, 0.03}, yaw_quat(0));  // clear of both
  CHECK(w.success());
}
