#pragma once
/// @file robot_model.hpp
/// The robot description every component shares: a robot TOML file (robots/<name>/robot.toml)
/// naming a URDF, the kinematic chain base_link -> tip_link, and the limits URDF cannot hold
/// (acceleration, jerk, Cartesian, workspace, gripper). Loaded once at start-up.

#include <Eigen/Geometry>

#include <array>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace gap {

/// Most joints a chain may have: fixed-size Eigen storage on the real-time path.
inline constexpr int kMaxJoints = 8;

/// Thrown when a robot description cannot be loaded or is inconsistent.
class RobotModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct JointLimits {
  double lower = 0.0;         ///< [rad] or [m]
  double upper = 0.0;
  double velocity = 0.0;      ///< [rad/s], > 0
  double effort = 0.0;        ///< [N m], > 0
  double acceleration = 0.0;  ///< [rad/s^2], > 0
  double jerk = 0.0;          ///< [rad/s^3], > 0
};

enum class JointType { kRevolute, kPrismatic };

/// One actuated joint of the chain. `origin` is the joint frame in the previous actuated
/// joint's frame (the base link for the first joint) at q = 0, with any fixed joints in
/// between folded in; the joint moves about/along `axis` (unit, joint frame). Continuous
/// joints are treated as revolute with limits of +-4 pi.
struct ChainJoint {
  std::string name;
  JointType type = JointType::kRevolute;
  Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  JointLimits limits;
};

struct CartesianLimits {
  double max_linear_velocity = 0.5;       ///< [m/s]
  double max_angular_velocity = 2.0;      ///< [rad/s]
  double max_linear_acceleration = 4.0;   ///< [m/s^2]
  double max_angular_acceleration = 15.0; ///< [rad/s^2]
  /// [m/s^3], [rad/s^3]; infinite (the default) when the description sets none.
  double max_linear_jerk = std::numeric_limits<double>::infinity();
  double max_angular_jerk = std::numeric_limits<double>::infinity();
  Eigen::Vector3d workspace_min{-1.0, -1.0, 0.0};  ///< [m] base frame
  Eigen::Vector3d workspace_max{1.0, 1.0, 1.0};
};

struct GripperLimits {
  double max_opening_m = 0.08;  ///< finger separation at opening 1
  double max_rate = 2.0;        ///< [1/s] opening units per second
};

class RobotModel {
 public:
  /// Load robots/<name>/robot.toml and the URDF it names.
  /// @throws RobotModelError naming the file and what is wrong.
  static RobotModel load(const std::string& robot_toml_path);
  /// Build from URDF text alone (acceleration/jerk limits set to `default_acceleration` and
  /// `default_jerk`); for tests and tools.
  static RobotModel from_urdf_string(const std::string& urdf, const std::string& base_link,
                                     const std::string& tip_link,
                                     double default_acceleration = 10.0,
                                     double default_jerk = 200.0);

  const std::string& name() const noexcept { return name_; }
  int num_joints() const noexcept { return static_cast<int>(joints_.size()); }
  const ChainJoint& joint(int i) const { return joints_.at(static_cast<size_t>(i)); }
  const std::vector<ChainJoint>& joints() const noexcept { return joints_; }
  /// Fixed transform from the last actuated joint's frame to the tip link.
  const Eigen::Isometry3d& tip_offset() const noexcept { return tip_offset_; }
  const CartesianLimits& cartesian() const noexcept { return cartesian_; }
  const GripperLimits& gripper() const noexcept { return gripper_; }
  /// [rad] IK and the servo keep this far inside the URDF position limits.
  double position_margin() const noexcept { return position_margin_; }
  /// Home configuration (zeros if the description has none).
  const std::vector<double>& home() const noexcept { return home_; }
  const std::string& urdf_path() const noexcept { return urdf_path_; }
  const std::string& urdf_text() const noexcept { return urdf_text_; }
  const std::string& base_link() const noexcept { return base_link_; }
  const std::string& tip_link() const noexcept { return tip_link_; }

 private:
  std::string name_;
  std::string urdf_path_;
  std::string urdf_text_;
  std::string base_link_;
  std::string tip_link_;
  std::vector<ChainJoint> joints_;
  Eigen::Isometry3d tip_offset_ = Eigen::Isometry3d::Identity();
  CartesianLimits cartesian_;
  GripperLimits gripper_;
  double position_margin_ = 0.0;
  std::vector<double> home_;
};

/// The robot description shipped with gap-stack (robots/gap6/robot.toml in the source tree,
/// overridable with $GAP_ROBOT).
std::string default_robot_path();

}  // namespace gap
