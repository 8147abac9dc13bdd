#pragma once
/// @file dynamics.hpp
/// Rigid-body dynamics of the robot description's chain: recursive Newton-Euler inverse
/// dynamics and its special case, the gravity torques g(q). The link masses and inertias come
/// from the URDF's <inertial> elements; each chain joint moves the link below it together
/// with everything rigidly attached up to the next chain joint (fixed joints folded in,
/// links on side branches such as gripper fingers lumped at their zero position: the two
/// mimic fingers of gap6 move symmetrically, so their common centre of mass, and with it
/// gravity, does not depend on the opening). Fixed-size storage: nothing allocates after
/// construction, so the drivers call gravity() every bus cycle.

#include <Eigen/Core>

#include <array>

#include "gap/common/kinematics.hpp"
#include "gap/common/robot_model.hpp"

namespace gap {

/// Mass properties of one body, in its joint's (child link's) frame.
struct BodyInertia {
  double mass = 0.0;                                     ///< [kg]
  Eigen::Vector3d com = Eigen::Vector3d::Zero();         ///< [m] centre of mass
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();     ///< [kg m^2] about the centre of mass
};

class Dynamics {
 public:
  /// Reads the inertials from the model's URDF text. `gravity` is the gravitational
  /// acceleration in the base frame.
  /// @throws RobotModelError if the URDF does not parse or lacks a chain joint.
  explicit Dynamics(const RobotModel& model, const Eigen::Vector3d& gravity = Eigen::Vector3d(0.0, 0.0, -9.81));

  int num_joints() const noexcept { return n_; }
  /// Whether the description has any mass below the first joint (false: a URDF without
  /// <inertial>s, and every torque here is zero).
  bool has_inertia() const noexcept { return total_mass_ > 0.0; }
  /// [kg] mass moved by the chain (payload included).
  double moved_mass() const noexcept { return total_mass_; }
  const BodyInertia& body(int i) const noexcept { return body_[static_cast<size_t>(i)]; }
  const Eigen::Vector3d& gravity_vector() const noexcept { return gravity_; }

  /// A point mass carried at the tip (tool frame, e.g. a grasped object or a tool the URDF
  /// does not describe), added to the last body. Replaces an earlier payload.
  void set_payload(double mass, const Eigen::Vector3d& com_in_tip);

  /// tau = M(q) ddq + C(q, dq) dq + g(q). Sizes must equal num_joints().
  void inverse_dynamics(const JointVector& q, const JointVector& dq, const JointVector& ddq,
                        JointVector* tau) const noexcept;
  /// tau = g(q): the joint torques that hold the chain still against gravity.
  void gravity(const JointVector& q, JointVector* tau) const noexcept;

 private:
  void update_total() noexcept;

  int n_ = 0;
  std::array<Eigen::Isometry3d, kMaxJoints> origin_{};
  std::array<Eigen::Vector3d, kMaxJoints> axis_{};
  std::array<bool, kMaxJoints> prismatic_{};
  std::array<BodyInertia, kMaxJoints> body_{};      // with the payload
  std::array<BodyInertia, kMaxJoints> urdf_body_{}; // from the URDF alone
  Eigen::Isometry3d tip_offset_ = Eigen::Isometry3d::Identity();
  Eigen::Vector3d gravity_{0.0, 0.0, -9.81};
  double total_mass_ = 0.0;
};

}  // namespace gap
