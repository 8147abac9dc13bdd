#include "gap/trainer/proprio.hpp"

#include <cmath>

#include "gap/common/kinematics.hpp"

namespace gap::trainer {

bool ProprioTracker::valid_pose(const double p[3], const double q[4], double g) noexcept {
  double n2 = 0.0;
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(q[i])) return false;
    n2 += q[i] * q[i];
  }
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(p[i])) return false;
  return std::isfinite(g) && n2 >= 0.25 && n2 <= 4.0;
}

const Eigen::Matrix3d& ProprioTracker::tool_down_rotation() noexcept {
  static const Eigen::Matrix3d r = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();  // Rx(pi)
  return r;
}

State7 ProprioTracker::update(const double p[3], const double q_wxyz[4], double g) noexcept {
  Eigen::Quaterniond q = gap::quat_from_wxyz(q_wxyz);
  q.normalize();
  if (!has_prev_) {
    // Measured from the tool-down orientation (base frame: R_0 = dR * R_down), not from the
    // identity: tool-down is a rotation by pi, where the log map picks +pi or -pi by the
    // sign of a sub-milliradian tilt; near R_down it is continuous and near zero.
    theta_ = gap::rotation_log(q.toRotationMatrix() * tool_down_rotation().transpose());
  } else {
    // Relative rotation in the base frame: R_t = dR * R_{t-1}.
    const Eigen::Matrix3d d = q.toRotationMatrix() * prev_.toRotationMatrix().transpose();
    theta_ += gap::rotation_log(d);
  }
  prev_ = q;
  has_prev_ = true;
  return State7{static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]),
                static_cast<float>(theta_.x()), static_cast<float>(theta_.y()),
                static_cast<float>(theta_.z()), static_cast<float>(g)};
}

}  // namespace gap::trainer
