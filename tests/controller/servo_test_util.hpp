#pragma once
// Helpers shared by the controller tests: the gap6 model, synthetic ARM_STATE messages in
// sim time, chunk builders, and a command checker that verifies every limit.
#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "gap/common/kinematics.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/controller/trajectory.hpp"

namespace gap::controller::testing {

inline const gap::RobotModel& gap6() {
  static const gap::RobotModel model =
      gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml");
  return model;
}

inline gap::controller::ServoConfig default_config() {
  gap::controller::ServoConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  return c;
}

/// A perfect arm: measured = commanded (q, dq), FK for the tool pose. Sim time in us.
struct FakeArm {
  explicit FakeArm(const gap::RobotModel& m, std::vector<double> q0 = {})
      : kin(m), n(m.num_joints()) {
    state.num_joints = n;
    state.q = q0.empty() ? std::vector<double>(static_cast<size_t>(n), 0.0) : q0;
    state.dq.assign(static_cast<size_t>(n), 0.0);
    state.tau.assign(static_cast<size_t>(n), 0.0);
    state.gripper = 1.0;
    state.command_seq = -1;
    update_pose();
  }
  void update_pose() {
    gap::JointVector q(n);
    for (int i = 0; i < n; ++i) q[i] = state.q[static_cast<size_t>(i)];
    const Eigen::Isometry3d t = kin.forward(q);
    for (int k = 0; k < 3; ++k) state.ee_position[k] = t.translation()[k];
    gap::quat_to_wxyz(Eigen::Quaterniond(t.linear()), state.ee_orientation);
  }
  /// Next state at utime + dt_us, following `cmd` exactly.
  const gap::arm_state_t& next(const gap::arm_command_t& cmd, int64_t dt_us = 1000) {
    if (cmd.num_joints == n && cmd.mode != gap::arm_command_t::MODE_DAMPING) {
      state.q = cmd.q;
      state.dq = cmd.dq;
    } else if (cmd.mode == gap::arm_command_t::MODE_DAMPING) {
      state.dq.assign(static_cast<size_t>(n), 0.0);
    }
    state.gripper = cmd.gripper;
    state.command_seq = cmd.seq;
    state.utime += dt_us;
    ++state.seq;
    update_pose();
    return state;
  }
  gap::Kinematics kin;
  int n;
  gap::arm_state_t state{};
};

inline Eigen::Isometry3d fk(const gap::RobotModel& m, const std::vector<double>& q) {
  gap::Kinematics kin(m);
  gap::JointVector v(m.num_joints());
  for (int i = 0; i < m.num_joints(); ++i) v[i] = q[static_cast<size_t>(i)];
  return kin.forward(v);
}

/// An EE chunk with every step at the same pose (a "go there and stay" chunk).
inline gap::action_chunk_t ee_chunk(int64_t obs_utime, int64_t seq, const Eigen::Vector3d& p,
                                    const Eigen::Quaterniond& q, double gripper = 1.0,
                                    int horizon = 9, double dt = 0.1, int64_t session = 1) {
  gap::action_chunk_t c;
  c.utime = obs_utime;
  c.seq = seq;
  c.obs_utime = obs_utime;
  c.session = session;
  c.source = "test";
  c.dt = dt;
  c.horizon = horizon;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  for (int i = 0; i < horizon; ++i) {
    c.position.push_back({p.x(), p.y(), p.z()});
    c.orientation.push_back({q.w(), q.x(), q.y(), q.z()});
    c.gripper.push_back(gripper);
  }
  c.num_joints = 0;
  return c;
}

/// Tracks consecutive commands and records the worst limit ratios (1.0 = at the limit).
struct LimitChecker {
  explicit LimitChecker(const gap::RobotModel& m) : n(m.num_joints()) {
    lim = gap::controller::JointTrajectory::limits_from(m, 1.0, 1.0);
    for (int i = 0; i < n; ++i) {
      lower.push_back(m.joint(i).limits.lower);
      upper.push_back(m.joint(i).limits.upper);
    }
  }
  void reset() { have = 0; }
  /// Feed one MODE_POSITION command at dt [s]; returns false on a hard violation.
  void add(const gap::arm_command_t& c, double dt) {
    std::vector<double> a(static_cast<size_t>(n), 0.0);
    for (int i = 0; i < n; ++i) {
      const auto k = static_cast<size_t>(i);
      const auto& l = lim[k];
      if (!std::isfinite(c.q[k]) || !std::isfinite(c.dq[k])) ++nonfinite;
      // Position: hard URDF limits must hold; soft limits (margin) are reported as ratio.
      if (c.q[k] < lower[k] || c.q[k] > upper[k]) ++hard_violations;
      soft_excess = std::max(soft_excess, std::max(c.q[k] - l.upper, l.lower - c.q[k]));
      worst_v = std::max(worst_v, std::fabs(c.dq[k]) / l.velocity);
      if (have >= 1) {
        a[k] = (c.dq[k] - prev_dq[k]) / dt;
        worst_a = std::max(worst_a, std::fabs(a[k]) / l.acceleration);
        // Position consistent with the velocity (no jump at a seam): |dq_pos - mean v| small.
        const double vbar = 0.5 * (c.dq[k] + prev_dq[k]);
        worst_pos_jump = std::max(worst_pos_jump, std::fabs((c.q[k] - prev_q[k]) - vbar * dt));
      }
      if (have >= 2) worst_j = std::max(worst_j, std::fabs(a[k] - prev_a[k]) / dt / l.jerk);
    }
    prev_q = c.q;
    prev_dq = c.dq;
    prev_a = a;
    have = std::min(have + 1, 2);
  }
  int n;
  std::array<gap::controller::AxisLimits, gap::kMaxJoints> lim{};
  std::vector<double> lower, upper, prev_q, prev_dq, prev_a;
  int have = 0;
  int nonfinite = 0, hard_violations = 0;
  double soft_excess = -1e9, worst_v = 0, worst_a = 0, worst_j = 0, worst_pos_jump = 0;
};

/// The commanded tool's twist J(q) dq, its rate and the rate of that (finite differences
/// between consecutive commands), as worst ratios to the robot's Cartesian limits (1.0 = at
/// the limit; jerk 0 where the robot sets no Cartesian jerk limit).
struct CartesianChecker {
  explicit CartesianChecker(const gap::RobotModel& m) : CartesianChecker(m, m.cartesian()) {}
  /// Against other limits than the robot's (same units).
  CartesianChecker(const gap::RobotModel& m, const gap::CartesianLimits& limits)
      : kin(m), n(m.num_joints()), cart(limits) {}
  void reset() { have = 0; }
  /// `braking`: a joint braked for a position limit in this tick or one of the two before
  /// (they enter the finite differences); its rates are recorded apart (*_braking).
  void add(const gap::arm_command_t& c, double dt, bool braking = false) {
    gap::JointVector q(n), dq(n);
    for (int i = 0; i < n; ++i) {
      q[i] = c.q[static_cast<size_t>(i)];
      dq[i] = c.dq[static_cast<size_t>(i)];
    }
    add(q, dq, dt, braking);
  }
  void add(const gap::JointVector& q, const gap::JointVector& dq, double dt, bool braking = false) {
    gap::Jacobian jac;
    Eigen::Isometry3d tip;
    kin.jacobian(q, &jac, &tip);
    const Eigen::Matrix<double, 6, 1> tw = jac * dq;
    lin_v = std::max(lin_v, tw.head<3>().norm() / cart.max_linear_velocity);
    ang_v = std::max(ang_v, tw.tail<3>().norm() / cart.max_angular_velocity);
    if (have >= 1) {
      const Eigen::Matrix<double, 6, 1> acc = (tw - prev) / dt;
      double& la = braking ? lin_a_braking : lin_a;
      double& aa = braking ? ang_a_braking : ang_a;
      la = std::max(la, acc.head<3>().norm() / cart.max_linear_acceleration);
      aa = std::max(aa, acc.tail<3>().norm() / cart.max_angular_acceleration);
      if (have >= 2) {
        const Eigen::Matrix<double, 6, 1> jerk = (acc - prev_acc) / dt;
        double& lj = braking ? lin_j_braking : lin_j;
        double& aj = braking ? ang_j_braking : ang_j;
        lj = std::max(lj, jerk.head<3>().norm() / cart.max_linear_jerk);
        aj = std::max(aj, jerk.tail<3>().norm() / cart.max_angular_jerk);
      }
      prev_acc = acc;
    }
    prev = tw;
    have = std::min(have + 1, 2);
  }
  gap::Kinematics kin;
  int n;
  gap::CartesianLimits cart;
  Eigen::Matrix<double, 6, 1> prev = Eigen::Matrix<double, 6, 1>::Zero(), prev_acc = prev;
  int have = 0;
  double lin_v = 0, ang_v = 0, lin_a = 0, ang_a = 0, lin_j = 0, ang_j = 0;
  double lin_a_braking = 0, ang_a_braking = 0, lin_j_braking = 0, ang_j_braking = 0;
};

}  // namespace gap::controller::testing
