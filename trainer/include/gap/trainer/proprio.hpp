#pragma once
/// @file proprio.hpp
/// The proprioceptive state s_t = [p(3), theta(3), g] that the dataset stores and that CPD
/// and the phase model read. theta is *continuous*: it starts at the rotation vector of the
/// first orientation relative to the tool-down orientation (tool_down_rotation()) and then
/// accumulates the rotation vectors of the relative rotations
/// between consecutive poses (base frame), so it never wraps at +-pi and
/// theta_j - theta_i is the sum of the step rotations (what the CPD motion needs).
/// gap-infer uses the same class online so that training and inference agree.

#include <array>

#include <Eigen/Geometry>

namespace gap::trainer {

/// Number of proprioceptive dimensions: position 3, continuous rotation vector 3, gripper 1.
inline constexpr int kStateDim = 7;
using State7 = std::array<float, kStateDim>;

/// Builds continuous proprioceptive states from a pose stream. Not thread-safe.
class ProprioTracker {
 public:
  /// True when the pose can be used: finite values and a quaternion of norm in [0.5, 2]
  /// (it is normalised inside update()).
  static bool valid_pose(const double position[3], const double quat_wxyz[4], double gripper) noexcept;

  /// Feeds the next pose (quaternion w, x, y, z) and returns s_t. The relative rotation
  /// between consecutive calls must be below pi (true at 10 Hz for any real arm).
  /// @pre valid_pose(position, quat_wxyz, gripper)
  State7 update(const double position[3], const double quat_wxyz[4], double gripper) noexcept;

  /// The origin of theta: the tool pointing down (Rx(pi), quaternion w,x,y,z = 0,1,0,0).
  /// The first pose of an episode gives theta = log(R_0 R_down^T); later ones add the
  /// base-frame rotation vectors of the steps, so theta never wraps and is ~0 for a tool
  /// pointing down whatever the tick the tracker started on.
  static const Eigen::Matrix3d& tool_down_rotation() noexcept;

  /// Forgets the previous pose (start of a new episode).
  void reset() noexcept { has_prev_ = false; }

 private:
  bool has_prev_ = false;
  Eigen::Quaterniond prev_;
  Eigen::Vector3d theta_ = Eigen::Vector3d::Zero();
};

}  // namespace gap::trainer
