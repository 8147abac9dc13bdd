// Robot description loading and kinematics: FK at known poses, Jacobian against finite
// differences, and clear errors for broken descriptions.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "gap/common/kinematics.hpp"

namespace {
std::string robot_path() { return std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml"; }
}  // namespace

TEST_CASE("gap6 description loads with limits from URDF and robot.toml", "[kinematics]") {
  const auto model = gap::RobotModel::load(robot_path());
  REQUIRE(model.num_joints() == 6);
  CHECK(model.joint(0).name == "joint1");
  CHECK(model.joint(5).name == "joint6");
  CHECK(model.joint(1).limits.lower == Approx(-2.0));
  CHECK(model.joint(0).limits.velocity == Approx(2.5));
  CHECK(model.joint(0).limits.acceleration == Approx(8.0));
  CHECK(model.joint(5).limits.jerk == Approx(400.0));
  CHECK(model.cartesian().workspace_min.z() == Approx(0.01));
  CHECK(model.cartesian().max_linear_jerk == Approx(400.0));
  CHECK(model.cartesian().max_angular_jerk == Approx(1600.0));
  CHECK(model.gripper().max_opening_m == Approx(0.08));
  CHECK(model.home().size() == 6);
}

TEST_CASE("forward kinematics at the zero configuration", "[kinematics]") {
  const gap::Kinematics kin(gap::RobotModel::load(robot_path()));
  const gap::JointVector q = gap::JointVector::Zero(6);
  const Eigen::Isometry3d tip = kin.forward(q);
  CHECK(tip.translation().isApprox(Eigen::Vector3d(0.30, 0.0, 0.35), 1e-12));
  // Tool z axis points down.
  CHECK((tip.linear() * Eigen::Vector3d::UnitZ()).isApprox(-Eigen::Vector3d::UnitZ(), 1e-12));
  // Joint 1 turns the whole arm about the base z axis.
  gap::JointVector q1 = q;
  q1[0] = M_PI / 2;
  CHECK(kin.forward(q1).translation().isApprox(Eigen::Vector3d(0.0, 0.30, 0.35), 1e-12));
}

TEST_CASE("geometric Jacobian matches finite differences", "[kinematics]") {
  const auto model = gap::RobotModel::load(robot_path());
  const gap::Kinematics kin(model);
  std::mt19937 rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    gap::JointVector q(6);
    for (int i = 0; i < 6; ++i)
      q[i] = std::uniform_real_distribution<double>(model.joint(i).limits.lower, model.joint(i).limits.upper)(rng);
    gap::Jacobian jac;
    Eigen::Isometry3d tip;
    kin.jacobian(q, &jac, &tip);
    CHECK(tip.isApprox(kin.forward(q), 1e-12));
    const double h = 1e-6;
    for (int i = 0; i < 6; ++i) {
      gap::JointVector qp = q, qm = q;
      qp[i] += h;
      qm[i] -= h;
      const Eigen::Isometry3d tp = kin.forward(qp), tm = kin.forward(qm);
      const Eigen::Vector3d v = (tp.translation() - tm.translation()) / (2 * h);
      const Eigen::Vector3d w = gap::rotation_log(tp.linear() * tm.linear().transpose()) / (2 * h);
      CHECK((jac.col(i).head<3>() - v).norm() < 1e-6);
      CHECK((jac.col(i).tail<3>() - w).norm() < 1e-6);
    }
  }
}

TEST_CASE("rotation log and exp are inverse, including near pi", "[kinematics]") {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 1000; ++trial) {
    Eigen::Vector3d axis(n(rng), n(rng), n(rng));
    axis.normalize();
    const double angle = trial < 10 ? M_PI - 1e-9 * trial : std::uniform_real_distribution<double>(0, M_PI)(rng);
    const Eigen::Vector3d v = axis * angle;
    const Eigen::Vector3d back = gap::rotation_log(gap::rotation_exp(v));
    CHECK(gap::rotation_exp(back).isApprox(gap::rotation_exp(v), 1e-9));
    CHECK(back.norm() <= M_PI + 1e-12);
  }
  CHECK(gap::rotation_log(Eigen::Matrix3d::Identity()).norm() == 0.0);
  double wxyz[4];
  gap::quat_to_wxyz(Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5), wxyz);
  CHECK(wxyz[0] == 0.5);
  CHECK(wxyz[2] == -0.5);
  CHECK(gap::quat_from_wxyz(wxyz).isApprox(Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5)));
}

TEST_CASE("broken robot descriptions give clear errors", "[kinematics]") {
  const auto dir = std::filesystem::temp_directory_path() / ("gap_robot_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  std::filesystem::copy_file(std::string(GAP_SOURCE_DIR) + "/robots/gap6/gap6.urdf", dir / "gap6.urdf",
                             std::filesystem::copy_options::overwrite_existing);
  auto write = [&](const std::string& text) {
    std::ofstream(dir / "robot.toml") << text;
    return (dir / "robot.toml").string();
  };
  const std::string head = "[robot]\nurdf = \"gap6.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tcp\"\n";
  const std::string limits = "[limits]\nacceleration = [1,1,1,1,1,1]\njerk = [1,1,1,1,1,1]\n";
  CHECK_NOTHROW(gap::RobotModel::load(write(head + limits)));
  // The tool jerk limits are optional: none (infinite) when absent; present, they must be > 0.
  CHECK(std::isinf(gap::RobotModel::load(write(head + limits)).cartesian().max_linear_jerk));
  CHECK(gap::RobotModel::load(write(head + limits + "[cartesian]\nmax_angular_jerk = 50.0\n")).cartesian().max_angular_jerk == Approx(50.0));
  CHECK_THROWS_WITH(gap::RobotModel::load(write(head + limits + "[cartesian]\nmax_linear_jerk = 0.0\n")),
                    Catch::Contains("cartesian.max_linear_jerk"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write(head + limits + "[cartesian]\nmax_angular_jerk = nan\n")),
                    Catch::Contains("cartesian.max_angular_jerk"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write(head + "[limits]\nacceleration = [1,1]\njerk = [1,1,1,1,1,1]\n")),
                    Catch::Contains("limits.acceleration"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write(head + "[limits]\nacceleration = [1,1,1,1,1,-1]\njerk = [1,1,1,1,1,1]\n")),
                    Catch::Contains("acceleration[5]"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write("[robot]\nurdf = \"nope.urdf\"\nbase_link = \"a\"\ntip_link = \"b\"\n")),
                    Catch::Contains("nope.urdf"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write("[robot]\nurdf = \"gap6.urdf\"\nbase_link = \"base_link\"\ntip_link = \"nolink\"\n" + limits)),
                    Catch::Contains("nolink"));
  CHECK_THROWS_WITH(gap::RobotModel::load(write(head + limits + "[home]\nq = [0,0,0,0,0,9]\n")),
                    Catch::Contains("home.q[5]"));
  CHECK_THROWS_AS(gap::RobotModel::load(write("[robot\n")), gap::RobotModelError);
  CHECK_THROWS_AS(gap::RobotModel::from_urdf_string("<robot", "a", "b"), gap::RobotModelError);
  std::filesystem::remove_all(dir);
}
