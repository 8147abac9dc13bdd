#include "gap/common/robot_model.hpp"

#include <toml++/toml.h>
#include <urdf_parser/urdf_parser.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace gap {

namespace {

Eigen::Isometry3d to_isometry(const urdf::Pose& pose) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.translation() = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  Eigen::Quaterniond q(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z);
  t.linear() = q.normalized().toRotationMatrix();
  return t;
}

std::vector<double> read_numbers(const toml::table& t, const std::string& key, const std::string& file) {
  std::vector<double> out;
  const toml::node_view<const toml::node> view = t.at_path(key);
  if (!view) return out;
  const toml::array* arr = view.as_array();
  if (arr == nullptr) throw RobotModelError(file + ": '" + key + "' must be an array of numbers");
  for (const auto& el : *arr) {
    if (auto i = el.value_exact<int64_t>()) out.push_back(static_cast<double>(*i));
    else if (auto d = el.value_exact<double>()) out.push_back(*d);
    else throw RobotModelError(file + ": '" + key + "' must be an array of numbers");
  }
  return out;
}

double read_number(const toml::table& t, const std::string& key, double fallback, const std::string& file) {
  const auto view = t.at_path(key);
  if (!view) return fallback;
  if (auto i = view.value_exact<int64_t>()) return static_cast<double>(*i);
  if (auto d = view.value_exact<double>()) return *d;
  throw RobotModelError(file + ": '" + key + "' must be a number");
}

std::string read_string(const toml::table& t, const std::string& key, const std::string& file) {
  auto v = t.at_path(key).value_exact<std::string>();
  if (!v) throw RobotModelError(file + ": '" + key + "' (string) is required");
  return *v;
}

void check_positive(double v, const std::string& what) {
  if (!(v > 0.0) || !std::isfinite(v)) throw RobotModelError(what + " must be a positive number");
}

}  // namespace

RobotModel RobotModel::from_urdf_string(const std::string& urdf_text, const std::string& base_link,
                                        const std::string& tip_link, double default_acceleration,
                                        double default_jerk) {
  urdf::ModelInterfaceSharedPtr urdf = urdf::parseURDF(urdf_text);
  if (!urdf) throw RobotModelError("URDF does not parse");
  if (!urdf->getLink(base_link)) throw RobotModelError("URDF has no link '" + base_link + "'");
  urdf::LinkConstSharedPtr link = urdf->getLink(tip_link);
  if (!link) throw RobotModelError("URDF has no link '" + tip_link + "'");

  // Walk tip -> base collecting joints, then fold fixed joints into their neighbours.
  std::vector<urdf::JointConstSharedPtr> path;
  while (link->name != base_link) {
    urdf::JointConstSharedPtr j = link->parent_joint;
    if (!j) throw RobotModelError("link '" + tip_link + "' is not below '" + base_link + "'");
    path.push_back(j);
    link = urdf->getLink(j->parent_link_name);
    if (!link) throw RobotModelError("URDF joint '" + j->name + "' has an unknown parent link");
  }
  RobotModel model;
  model.name_ = urdf->getName();
  model.urdf_text_ = urdf_text;
  model.base_link_ = base_link;
  model.tip_link_ = tip_link;
  Eigen::Isometry3d pending = Eigen::Isometry3d::Identity();
  for (auto it = path.rbegin(); it != path.rend(); ++it) {
    const urdf::Joint& j = **it;
    pending = pending * to_isometry(j.parent_to_joint_origin_transform);
    if (j.type == urdf::Joint::FIXED) continue;
    if (j.type != urdf::Joint::REVOLUTE && j.type != urdf::Joint::CONTINUOUS &&
        j.type != urdf::Joint::PRISMATIC)
      throw RobotModelError("joint '" + j.name + "': only revolute, continuous, prismatic and fixed joints are supported");
    ChainJoint cj;
    cj.name = j.name;
    cj.type = j.type == urdf::Joint::PRISMATIC ? JointType::kPrismatic : JointType::kRevolute;
    cj.origin = pending;
    pending = Eigen::Isometry3d::Identity();
    cj.axis = Eigen::Vector3d(j.axis.x, j.axis.y, j.axis.z);
    if (cj.axis.norm() < 1e-9) throw RobotModelError("joint '" + j.name + "' has a zero axis");
    cj.axis.normalize();
    if (j.type == urdf::Joint::CONTINUOUS) {
      cj.limits.lower = -4.0 * M_PI;
      cj.limits.upper = 4.0 * M_PI;
    } else {
      if (!j.limits) throw RobotModelError("joint '" + j.name + "' has no <limit>");
      cj.limits.lower = j.limits->lower;
      cj.limits.upper = j.limits->upper;
      if (!(cj.limits.lower < cj.limits.upper))
        throw RobotModelError("joint '" + j.name + "': lower limit must be below upper");
    }
    cj.limits.velocity = j.limits ? j.limits->velocity : 0.0;
    cj.limits.effort = j.limits ? j.limits->effort : 0.0;
    check_positive(cj.limits.velocity, "joint '" + j.name + "' velocity limit");
    check_positive(cj.limits.effort, "joint '" + j.name + "' effort limit");
    cj.limits.acceleration = default_acceleration;
    cj.limits.jerk = default_jerk;
    model.joints_.push_back(cj);
  }
  if (model.joints_.empty()) throw RobotModelError("chain has no actuated joint");
  if (model.num_joints() > kMaxJoints)
    throw RobotModelError("chain has " + std::to_string(model.num_joints()) + " joints; at most " +
                          std::to_string(kMaxJoints) + " are supported");
  model.tip_offset_ = pending;
  model.home_.assign(model.joints_.size(), 0.0);
  return model;
}

RobotModel RobotModel::load(const std::string& path) {
  toml::table t;
  try {
    t = toml::parse_file(path);
  } catch (const toml::parse_error& err) {
    std::ostringstream os;
    os << path << ": " << err.description() << " (line " << err.source().begin.line << ")";
    throw RobotModelError(os.str());
  }
  const std::filesystem::path dir = std::filesystem::absolute(path).parent_path();
  const std::string urdf_rel = read_string(t, "robot.urdf", path);
  const std::string urdf_path = (dir / urdf_rel).lexically_normal().string();
  std::ifstream in(urdf_path);
  if (!in) throw RobotModelError(path + ": cannot read URDF '" + urdf_path + "'");
  std::stringstream text;
  text << in.rdbuf();

  RobotModel model;
  try {
    model = from_urdf_string(text.str(), read_string(t, "robot.base_link", path),
                             read_string(t, "robot.tip_link", path));
  } catch (const RobotModelError& e) {
    throw RobotModelError(urdf_path + ": " + e.what());
  }
  if (auto name = t.at_path("robot.name").value_exact<std::string>()) model.name_ = *name;
  model.urdf_path_ = urdf_path;

  const size_t n = model.joints_.size();
  const auto acc = read_numbers(t, "limits.acceleration", path);
  const auto jerk = read_numbers(t, "limits.jerk", path);
  if (acc.size() != n || jerk.size() != n)
    throw RobotModelError(path + ": limits.acceleration and limits.jerk need " + std::to_string(n) +
                          " entries, one per joint of the chain");
  for (size_t i = 0; i < n; ++i) {
    check_positive(acc[i], path + ": limits.acceleration[" + std::to_string(i) + "]");
    check_positive(jerk[i], path + ": limits.jerk[" + std::to_string(i) + "]");
    model.joints_[i].limits.acceleration = acc[i];
    model.joints_[i].limits.jerk = jerk[i];
  }
  model.position_margin_ = read_number(t, "limits.position_margin", 0.0, path);
  if (model.position_margin_ < 0.0) throw RobotModelError(path + ": limits.position_margin must be >= 0");

  CartesianLimits& c = model.cartesian_;
  c.max_linear_velocity = read_number(t, "cartesian.max_linear_velocity", c.max_linear_velocity, path);
  c.max_angular_velocity = read_number(t, "cartesian.max_angular_velocity", c.max_angular_velocity, path);
  c.max_linear_acceleration = read_number(t, "cartesian.max_linear_acceleration", c.max_linear_acceleration, path);
  c.max_angular_acceleration = read_number(t, "cartesian.max_angular_acceleration", c.max_angular_acceleration, path);
  check_positive(c.max_linear_velocity, path + ": cartesian.max_linear_velocity");
  check_positive(c.max_angular_velocity, path + ": cartesian.max_angular_velocity");
  check_positive(c.max_linear_acceleration, path + ": cartesian.max_linear_acceleration");
  check_positive(c.max_angular_acceleration, path + ": cartesian.max_angular_acceleration");
  c.max_linear_jerk = read_number(t, "cartesian.max_linear_jerk", c.max_linear_jerk, path);
  c.max_angular_jerk = read_number(t, "cartesian.max_angular_jerk", c.max_angular_jerk, path);
  // Optional: unset (or inf) means no Cartesian jerk limit.
  if (!(c.max_linear_jerk > 0.0)) throw RobotModelError(path + ": cartesian.max_linear_jerk must be a positive number");
  if (!(c.max_angular_jerk > 0.0)) throw RobotModelError(path + ": cartesian.max_angular_jerk must be a positive number");
  const auto wmin = read_numbers(t, "cartesian.workspace_min", path);
  const auto wmax = read_numbers(t, "cartesian.workspace_max", path);
  if (!wmin.empty() || !wmax.empty()) {
    if (wmin.size() != 3 || wmax.size() != 3)
      throw RobotModelError(path + ": cartesian.workspace_min/max need 3 entries each");
    c.workspace_min = Eigen::Vector3d(wmin[0], wmin[1], wmin[2]);
    c.workspace_max = Eigen::Vector3d(wmax[0], wmax[1], wmax[2]);
    if ((c.workspace_min.array() >= c.workspace_max.array()).any())
      throw RobotModelError(path + ": cartesian.workspace_min must be below workspace_max");
  }
  model.gripper_.max_opening_m = read_number(t, "gripper.max_opening_m", model.gripper_.max_opening_m, path);
  model.gripper_.max_rate = read_number(t, "gripper.max_rate", model.gripper_.max_rate, path);
  check_positive(model.gripper_.max_opening_m, path + ": gripper.max_opening_m");
  check_positive(model.gripper_.max_rate, path + ": gripper.max_rate");

  const auto home = read_numbers(t, "home.q", path);
  if (!home.empty()) {
    if (home.size() != n) throw RobotModelError(path + ": home.q needs " + std::to_string(n) + " entries");
    for (size_t i = 0; i < n; ++i) {
      const JointLimits& l = model.joints_[i].limits;
      if (home[i] < l.lower || home[i] > l.upper)
        throw RobotModelError(path + ": home.q[" + std::to_string(i) + "] is outside the joint limits");
    }
    model.home_ = home;
  }
  return model;
}

std::string default_robot_path() {
  const char* env = std::getenv("GAP_ROBOT");
  if (env != nullptr && env[0] != '\0') return env;
  return std::string(GAP_SOURCE_DIR_FOR_ROBOTS) + "/robots/gap6/robot.toml";
}

}  // namespace gap
