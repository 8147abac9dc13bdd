// gap::Dynamics (our recursive Newton-Euler on the URDF's inertials) against MuJoCo 2.2 on
// the MJCF twin of the same arm (sim_bridge/models/gap6_arm.xml inside the pick_place scene):
// gravity torques = qfrc_bias at zero velocity, bias with velocities = C(q, dq) dq + g(q),
// and full inverse dynamics = mj_rne with accelerations, for many random poses.
#include <catch2/catch.hpp>

#include <mujoco/mujoco.h>

#include <cmath>
#include <memory>
#include <random>
#include <string>

#include "gap/common/dynamics.hpp"

using namespace gap;

namespace {

struct MjArm {
  mjModel* m = nullptr;
  mjData* d = nullptr;
  int qpos[kMaxJoints] = {}, dof[kMaxJoints] = {};
  int finger_qpos[2] = {}, finger_dof[2] = {};

  MjArm() {
    char error[1000] = "";
    const std::string path = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models/scene_pick_place.xml";
    m = mj_loadXML(path.c_str(), nullptr, error, sizeof error);
    if (m == nullptr) FAIL("MuJoCo: " << error);
    d = mj_makeData(m);
    for (int i = 0; i < 6; ++i) {
      const std::string name = "joint" + std::to_string(i + 1);
      const int j = mj_name2id(m, mjOBJ_JOINT, name.c_str());
      REQUIRE(j >= 0);
      qpos[i] = m->jnt_qposadr[j];
      dof[i] = m->jnt_dofadr[j];
    }
    const char* fingers[2] = {"finger_left_joint", "finger_right_joint"};
    for (int f = 0; f < 2; ++f) {
      const int j = mj_name2id(m, mjOBJ_JOINT, fingers[f]);
      REQUIRE(j >= 0);
      finger_qpos[f] = m->jnt_qposadr[j];
      finger_dof[f] = m->jnt_dofadr[j];
    }
  }
  ~MjArm() {
    mj_deleteData(d);
    mj_deleteModel(m);
  }
  /// qfrc_bias (flg_acc = false) or mj_rne with qacc (true) for the arm's dofs.
  JointVector torques(const JointVector& q, const JointVector& dq, const JointVector& ddq, double finger,
                      bool with_acc) {
    mju_zero(d->qvel, m->nv);
    mju_zero(d->qacc, m->nv);
    for (int i = 0; i < 6; ++i) {
      d->qpos[qpos[i]] = q[i];
      d->qvel[dof[i]] = dq[i];
    }
    for (int f = 0; f < 2; ++f) d->qpos[finger_qpos[f]] = finger;
    mj_forward(m, d);  // computes qacc: ours go in afterwards
    JointVector out(6);
    if (with_acc) {
      mju_zero(d->qacc, m->nv);
      for (int i = 0; i < 6; ++i) d->qacc[dof[i]] = ddq[i];
      std::unique_ptr<mjtNum[]> r(new mjtNum[static_cast<size_t>(m->nv)]);
      mj_rne(m, d, 1, r.get());
      for (int i = 0; i < 6; ++i) out[i] = r[static_cast<size_t>(dof[i])];
    } else {
      for (int i = 0; i < 6; ++i) out[i] = d->qfrc_bias[dof[i]];
    }
    return out;
  }
};

RobotModel gap6() { return RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml"); }

JointVector random_pose(const RobotModel& model, std::mt19937& rng) {
  JointVector q(model.num_joints());
  for (int i = 0; i < model.num_joints(); ++i) {
    const JointLimits& l = model.joint(i).limits;
    q[i] = std::uniform_real_distribution<double>(l.lower, l.upper)(rng);
  }
  return q;
}

constexpr int kPoses = 2000;
constexpr double kTol = 1e-9;  // [N m]: both sides are exact rigid-body dynamics in doubles

}  // namespace

TEST_CASE("gravity: g(q) equals MuJoCo's qfrc_bias at zero velocity for random poses", "[gravity]") {
  const RobotModel model = gap6();
  const Dynamics dyn(model);
  REQUIRE(dyn.has_inertia());
  CHECK(dyn.moved_mass() == Approx(1.5 + 1.8 + 1.0 + 0.8 + 0.5 + 0.4 + 0.1));
  MjArm mj;
  std::mt19937 rng(18);
  std::uniform_real_distribution<double> opening(0.0, 0.04);
  double worst = 0.0, largest = 0.0;
  const JointVector zero = JointVector::Zero(6);
  for (int k = 0; k < kPoses; ++k) {
    const JointVector q = random_pose(model, rng);
    JointVector g;
    dyn.gravity(q, &g);
    // The fingers open symmetrically (mimic): their common centre of mass stays put.
    const JointVector ref = mj.torques(q, zero, zero, opening(rng), false);
    worst = std::max(worst, (g - ref).cwiseAbs().maxCoeff());
    largest = std::max(largest, ref.cwiseAbs().maxCoeff());
  }
  INFO("max |g - qfrc_bias| over " << kPoses << " poses: " << worst << " N m (largest torque " << largest << ")");
  CHECK(worst < kTol);
  CHECK(largest > 5.0);  // the poses do load the arm
}

TEST_CASE("gravity: RNE with velocities and accelerations equals MuJoCo's inverse dynamics", "[gravity]") {
  const RobotModel model = gap6();
  const Dynamics dyn(model);
  MjArm mj;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> vel(-2.5, 2.5), acc(-10.0, 10.0);
  double worst_bias = 0.0, worst_full = 0.0;
  for (int k = 0; k < kPoses; ++k) {
    const JointVector q = random_pose(model, rng);
    JointVector dq(6), ddq(6);
    for (int i = 0; i < 6; ++i) {
      dq[i] = vel(rng);
      ddq[i] = acc(rng);
    }
    JointVector tau;
    dyn.inverse_dynamics(q, dq, JointVector::Zero(6), &tau);
    worst_bias = std::max(worst_bias, (tau - mj.torques(q, dq, JointVector::Zero(6), 0.0, false)).cwiseAbs().maxCoeff());
    dyn.inverse_dynamics(q, dq, ddq, &tau);
    worst_full = std::max(worst_full, (tau - mj.torques(q, dq, ddq, 0.0, true)).cwiseAbs().maxCoeff());
  }
  INFO("bias: " << worst_bias << " N m, with accelerations: " << worst_full << " N m");
  CHECK(worst_bias < kTol);
  CHECK(worst_full < kTol);
}

TEST_CASE("gravity: a payload at the tip adds m g times its lever arm", "[gravity]") {
  const RobotModel model = gap6();
  Dynamics dyn(model);
  const Kinematics kin(model);
  std::mt19937 rng(3);
  for (int k = 0; k < 200; ++k) {
    const JointVector q = random_pose(model, rng);
    JointVector g0, g1;
    dyn.set_payload(0.0, Eigen::Vector3d::Zero());
    dyn.gravity(q, &g0);
    dyn.set_payload(0.5, Eigen::Vector3d::Zero());
    dyn.gravity(q, &g1);
    // tau = -J^T F with F = m g at the tool centre point (the linear rows of J).
    Jacobian jac;
    kin.jacobian(q, &jac, nullptr);
    const JointVector expected = -(jac.topRows<3>().transpose() * (0.5 * dyn.gravity_vector()));
    CHECK((g1 - g0 - expected).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("gravity: a URDF without inertials has none and gives zero torques", "[gravity]") {
  const std::string urdf = R"(<robot name="bare">
    <link name="a"/><link name="b"/>
    <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
      <limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>)";
  const RobotModel model = RobotModel::from_urdf_string(urdf, "a", "b");
  const Dynamics dyn(model);
  CHECK_FALSE(dyn.has_inertia());
  JointVector g;
  dyn.gravity(JointVector::Constant(1, 0.5), &g);
  CHECK(g[0] == 0.0);
}
