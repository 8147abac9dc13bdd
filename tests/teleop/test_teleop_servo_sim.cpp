// gap-teleop's node driving the real gap-servo and gap-sim in lockstep over memq://, fed by a
// scripted gamepad stream on ARM_STATE time: the arm moves as commanded, the servo accepts
// every chunk, the gripper closes on request, and after the deadman is released the chunks'
// expiry brings the arm to a hold. EPISODE marks carry SIM_TASK's task.
#include <catch2/catch.hpp>

#include <gap/servo_status_t.hpp>

#include <cstdio>

#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/sim_node.hpp"
#include "gap/teleop/teleop_node.hpp"
#include "teleop_test_util.hpp"

using namespace gap::teleop;
using namespace gap::teleop::testing;

TEST_CASE("teleop drives gap-servo + gap-sim in lockstep, and the deadman brings the arm to a hold", "[integration]") {
  const std::string robot_path = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  const auto robot = gap::RobotModel::load(robot_path);
  gap::sim_bridge::SimConfig sc;
  sc.robot = robot_path;
  sc.models_dir = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models";
  sc.camera.enabled = false;
  gap::controller::ServoConfig servo_cfg;
  servo_cfg.robot = robot_path;

  Script s;
  s.tap(0.2, BTN_START);                                       // episode 0
  s.key(0.3, BTN_TL, 1).abs(0.4, ABS_Y, -32767).abs(1.4, ABS_Y, 0);  // +x at 0.1 m/s for 1 s
  s.tap(1.6, BTN_SOUTH);                                       // gripper toggle: close
  s.key(2.4, BTN_TL, 0);                                       // release: the arm holds
  s.tap(3.0, BTN_NORTH);                                       // success
  s.add(3.5, EV_SYN, SYN_REPORT, 0);
  EvdevConfig ec;
  ec.device = s.write("servo_sim");
  TeleopConfig tc;
  tc.input = "evdev";
  tc.clock = "arm_state";

  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sc);
  gap::controller::ServoNode servo(node, robot, servo_cfg);
  EvdevDevice device(ec);
  TeleopNode teleop(node, tc, device);
  Recorder rec(node);

  int64_t t_start = -1;
  Eigen::Vector3d p_engage = Eigen::Vector3d::Zero(), p_release = Eigen::Vector3d::Zero();
  Eigen::Vector3d p_hold_start = Eigen::Vector3d::Zero(), p_end = Eigen::Vector3d::Zero();
  double gripper_after_close = 1.0;
  int missing = 0;
  for (;;) {
    sim.publish();
    const gap::arm_state_t& st = sim.last_state();
    if (t_start < 0) t_start = st.utime;
    const double t = static_cast<double>(st.utime - t_start) * 1e-6;
    if (t > 4.0) break;
    node.handle_pending();
    teleop.step();
    for (int pump = 0; pump < 8 && !sim.command_ready(); ++pump) node.handle_pending();
    if (!sim.command_ready()) ++missing;
    sim.advance();
    rec.drain(st.utime - t_start);
    const Eigen::Vector3d p(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
    if (std::abs(t - 0.3) < 0.0005) p_engage = p;
    if (std::abs(t - 2.4) < 0.0005) p_release = p;
    if (std::abs(t - 3.5) < 0.0005) p_hold_start = p;
    if (std::abs(t - 2.3) < 0.0005) gripper_after_close = st.gripper;
    p_end = p;
  }
  const gap::servo_status_t& status = servo.status();
  std::printf("teleop + servo + sim: %zu chunks, servo received %lld rejected %lld, moved %.4f %.4f %.4f m, "
              "hold drift %.5f m, gripper %.3f\n",
              rec.chunk_list.size(), static_cast<long long>(status.chunks_received),
              static_cast<long long>(status.chunks_rejected), (p_release - p_engage).x(), (p_release - p_engage).y(),
              (p_release - p_engage).z(), (p_end - p_hold_start).norm(), gripper_after_close);
  CHECK(missing == 0);
  CHECK(rec.chunk_list.size() >= 20);
  CHECK(status.chunks_received >= 20);
  CHECK(status.chunks_rejected == 0);
  // 1 s at 0.1 m/s along +x; the other axes stay.
  const Eigen::Vector3d moved = p_release - p_engage;
  CHECK(moved.x() == Approx(0.10).margin(0.02));
  CHECK(std::abs(moved.y()) < 0.005);
  CHECK(std::abs(moved.z()) < 0.005);
  CHECK(gripper_after_close < 0.3);
  // After the release: the stop chunk, its expiry, a hold.
  CHECK(status.state == +gap::servo_status_t::STATE_HOLDING);
  CHECK((p_end - p_hold_start).norm() < 0.001);
  CHECK(servo.core().counters().expiries >= 1);
  const auto& ev = rec.episode_list;
  REQUIRE(ev.size() == 2);
  CHECK(ev[0].task == "pick_place");
  CHECK(ev[1].success);
  CHECK(ev[1].steps > 15);
}
