#include "gap/common/dynamics.hpp"

#include <urdf_parser/urdf_parser.h>

#include <functional>
#include <set>
#include <string>

namespace gap {

namespace {

Eigen::Isometry3d to_isometry(const urdf::Pose& pose) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.translation() = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  t.linear() = Eigen::Quaterniond(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z)
                   .normalized()
                   .toRotationMatrix();
  return t;
}

Eigen::Matrix3d skew_sq(const Eigen::Vector3d& c) {  // |c|^2 E - c c^T (parallel axis term)
  return c.squaredNorm() * Eigen::Matrix3d::Identity() - c * c.transpose();
}

/// Sum of inertials in one frame: mass, first moment and inertia about the frame's origin.
struct Accumulator {
  double mass = 0.0;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  Eigen::Matrix3d inertia_origin = Eigen::Matrix3d::Zero();

  void add(double m, const Eigen::Vector3d& com, const Eigen::Matrix3d& inertia_com) {
    if (!(m > 0.0)) return;
    mass += m;
    moment += m * com;
    inertia_origin += inertia_com + m * skew_sq(com);
  }
  BodyInertia body() const {
    BodyInertia b;
    b.mass = mass;
    if (mass > 0.0) {
      b.com = moment / mass;
      b.inertia = inertia_origin - mass * skew_sq(b.com);
    }
    return b;
  }
};

}  // namespace

Dynamics::Dynamics(const RobotModel& model, const Eigen::Vector3d& gravity)
    : n_(model.num_joints()), gravity_(gravity) {
  for (int i = 0; i < n_; ++i) {
    const ChainJoint& j = model.joint(i);
    origin_[static_cast<size_t>(i)] = j.origin;
    axis_[static_cast<size_t>(i)] = j.axis;
    prismatic_[static_cast<size_t>(i)] = j.type == JointType::kPrismatic;
  }
  tip_offset_ = model.tip_offset();

  const urdf::ModelInterfaceSharedPtr urdf = urdf::parseURDF(model.urdf_text());
  if (!urdf) throw RobotModelError("Dynamics: the robot's URDF does not parse");
  std::set<std::string> chain;
  for (int i = 0; i < n_; ++i) chain.insert(model.joint(i).name);
  for (int i = 0; i < n_; ++i) {
    const urdf::JointConstSharedPtr joint = urdf->getJoint(model.joint(i).name);
    if (!joint) throw RobotModelError("Dynamics: URDF has no joint '" + model.joint(i).name + "'");
    Accumulator acc;
    // Everything below joint i's child link up to (not including) the next chain joint,
    // in that link's frame; side-branch joints at their zero position.
    std::function<void(const urdf::Link&, const Eigen::Isometry3d&)> walk =
        [&](const urdf::Link& link, const Eigen::Isometry3d& t) {
          if (link.inertial) {
            const urdf::Inertial& in = *link.inertial;
            const Eigen::Isometry3d p = t * to_isometry(in.origin);
            Eigen::Matrix3d ic;
            ic << in.ixx, in.ixy, in.ixz, in.ixy, in.iyy, in.iyz, in.ixz, in.iyz, in.izz;
            acc.add(in.mass, p.translation(), p.linear() * ic * p.linear().transpose());
          }
          for (const auto& cj : link.child_joints) {
            if (chain.count(cj->name) != 0) continue;
            const urdf::LinkConstSharedPtr child = urdf->getLink(cj->child_link_name);
            if (child) walk(*child, t * to_isometry(cj->parent_to_joint_origin_transform));
          }
        };
    const urdf::LinkConstSharedPtr child = urdf->getLink(joint->child_link_name);
    if (child) walk(*child, Eigen::Isometry3d::Identity());
    urdf_body_[static_cast<size_t>(i)] = acc.body();
  }
  body_ = urdf_body_;
  update_total();
}

void Dynamics::update_total() noexcept {
  total_mass_ = 0.0;
  for (int i = 0; i < n_; ++i) total_mass_ += body_[static_cast<size_t>(i)].mass;
}

void Dynamics::set_payload(double mass, const Eigen::Vector3d& com_in_tip) {
  body_ = urdf_body_;
  if (n_ > 0 && mass > 0.0) {
    const auto last = static_cast<size_t>(n_ - 1);
    Accumulator acc;
    acc.add(body_[last].mass, body_[last].com, body_[last].inertia);
    acc.add(mass, tip_offset_ * com_in_tip, Eigen::Matrix3d::Zero());
    body_[last] = acc.body();
  }
  update_total();
}

void Dynamics::inverse_dynamics(const JointVector& q, const JointVector& dq, const JointVector& ddq,
                                JointVector* tau) const noexcept {
  // Classic RNE in the base frame. The base "accelerates" at -g, so gravity enters as an
  // inertial force on every body.
  std::array<Eigen::Vector3d, kMaxJoints> z{}, o{}, c{}, f{}, n{};
  std::array<Eigen::Vector3d, kMaxJoints> force{}, torque{};
  Eigen::Vector3d w = Eigen::Vector3d::Zero(), dw = Eigen::Vector3d::Zero();
  Eigen::Vector3d a = -gravity_;
  Eigen::Vector3d o_prev = Eigen::Vector3d::Zero();
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  for (int i = 0; i < n_; ++i) {
    const auto k = static_cast<size_t>(i);
    t = t * origin_[k];
    z[k] = t.linear() * axis_[k];
    if (prismatic_[k]) {
      t.translation() += z[k] * q[i];
    } else {
      t.linear() = t.linear() * Eigen::AngleAxisd(q[i], axis_[k]).toRotationMatrix();
    }
    o[k] = t.translation();
    const Eigen::Vector3d r = o[k] - o_prev;
    // Origin of body i: a point of body i-1 (revolute), or sliding along it (prismatic).
    a = a + dw.cross(r) + w.cross(w.cross(r));
    if (prismatic_[k]) {
      a += 2.0 * w.cross(z[k] * dq[i]) + z[k] * ddq[i];
    } else {
      dw = dw + z[k] * ddq[i] + w.cross(z[k] * dq[i]);
      w = w + z[k] * dq[i];
    }
    const BodyInertia& b = body_[k];
    const Eigen::Vector3d rc = t.linear() * b.com;  // origin -> centre of mass, base frame
    c[k] = rc;
    const Eigen::Vector3d ac = a + dw.cross(rc) + w.cross(w.cross(rc));
    const Eigen::Matrix3d inertia = t.linear() * b.inertia * t.linear().transpose();
    force[k] = b.mass * ac;
    torque[k] = inertia * dw + w.cross(inertia * w);
    o_prev = o[k];
  }
  tau->resize(n_);
  Eigen::Vector3d f_next = Eigen::Vector3d::Zero(), n_next = Eigen::Vector3d::Zero();
  for (int i = n_ - 1; i >= 0; --i) {
    const auto k = static_cast<size_t>(i);
    const Eigen::Vector3d r_next = i + 1 < n_ ? Eigen::Vector3d(o[k + 1] - o[k]) : Eigen::Vector3d::Zero();
    f[k] = force[k] + f_next;
    n[k] = torque[k] + n_next + c[k].cross(force[k]) + r_next.cross(f_next);
    (*tau)[i] = prismatic_[k] ? z[k].dot(f[k]) : z[k].dot(n[k]);
    f_next = f[k];
    n_next = n[k];
  }
}

void Dynamics::gravity(const JointVector& q, JointVector* tau) const noexcept {
  // RNE at rest collapses to statics: joint i carries the weight of everything below it,
  // i.e. mass M_i at the centre of mass S_i / M_i. One forward pass for the frames, one
  // backward pass accumulating M_i and S_i (first moment): O(n), no inertia tensors.
  std::array<Eigen::Vector3d, kMaxJoints> z{}, o{}, c{};
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  for (int i = 0; i < n_; ++i) {
    const auto k = static_cast<size_t>(i);
    t = t * origin_[k];
    z[k] = t.linear() * axis_[k];
    if (prismatic_[k]) {
      t.translation() += z[k] * q[i];
    } else {
      t.linear() = t.linear() * Eigen::AngleAxisd(q[i], axis_[k]).toRotationMatrix();
    }
    o[k] = t.translation();
    c[k] = t * body_[k].com;
  }
  tau->resize(n_);
  double mass = 0.0;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  for (int i = n_ - 1; i >= 0; --i) {
    const auto k = static_cast<size_t>(i);
    mass += body_[k].mass;
    moment += body_[k].mass * c[k];
    // The joint holds the weight m g at the centre of mass: tau = z . (r x (-M g)).
    const Eigen::Vector3d weight = -mass * gravity_;
    (*tau)[i] = prismatic_[k] ? z[k].dot(weight) : z[k].dot((moment - mass * o[k]).cross(-gravity_));
  }
}

}  // namespace gap
