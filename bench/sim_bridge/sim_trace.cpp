// gap-sim-trace: runs one expert episode in lockstep and prints, every 0.1 s of sim time,
// the expert's phase, the tool centre point, the gripper and the task objects (debugging aid
// for the scripted experts; not a benchmark).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "gap/common/app.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/kinematics.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace {

// One line: the commanded and the measured tool, the expert's phase, the gripper, the
// flags, the servo's state and the task objects.
void print_tick(gap::sim_bridge::SimNode& sim, const gap::controller::ServoNode& servo,
                const gap::sim_bridge::ExpertNode& expert, const gap::Kinematics& kin, gap::sim_task_t* task) {
  const auto& s = sim.last_state();
  sim.world().fill_sim_task(task);
  gap::JointVector qc(6);
  const auto& cmd = servo.last_command();
  for (int i = 0; i < 6 && cmd.q.size() == 6; ++i) qc[i] = cmd.q[static_cast<size_t>(i)];
  const Eigen::Vector3d pc = kin.forward(qc).translation();
  std::printf("cmd=(%.3f %.3f %.3f) err=%.4f ", pc.x(), pc.y(), pc.z(), servo.status().tracking_error_m);
  std::printf("t=%5.2f %-9s tcp=(%.3f %.3f %.3f) g=%.2f flags=%d servo=%d |", sim.world().elapsed_s(),
              expert.last_plan().phase_name.c_str(), s.ee_position[0], s.ee_position[1], s.ee_position[2],
              s.gripper, s.fault_flags, servo.status().state);
  for (int i = 0; i < task->num_objects; ++i) {
    const auto& p = task->object_position[static_cast<size_t>(i)];
    std::printf(" %s=(%.3f %.3f %.3f)", task->object_name[static_cast<size_t>(i)].c_str(), p[0], p[1], p[2]);
  }
  std::printf("\n");
}

// The episode in lockstep, a line every 100 ticks; 0 on success, 1 at the time limit.
int trace(gap::sim_bridge::SimConfig sc, const char* ik_gain) {
  sc.camera.enabled = false;
  const gap::RobotModel robot = gap::RobotModel::load(sc.robot);
  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sc);
  gap::controller::ServoConfig vc;
  if (ik_gain != nullptr) vc.ik_position_gain = vc.ik_orientation_gain = std::atof(ik_gain);
  gap::controller::ServoNode servo(node, robot, vc);
  gap::sim_bridge::ExpertNode expert(node, gap::sim_bridge::ExpertConfig{});
  gap::sim_task_t task{};
  const gap::Kinematics kin(robot);
  const double limit = sim.world().task().time_limit_s;
  for (int64_t k = 0; sim.world().elapsed_s() < limit; ++k) {
    sim.lockstep_tick();
    if (k % 100 == 0) print_tick(sim, servo, expert, kin, &task);
    if (sim.world().success()) {
      std::printf("success at %.2f s\n", sim.world().elapsed_s());
      return 0;
    }
  }
  std::printf("FAILED (time limit)\n");
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-sim-trace: one scripted-expert episode in lockstep, a line per 0.1 s of sim time (phase, tool, "
               "gripper, objects); exit 0 on success, 1 at the time limit. $IKG overrides the servo's IK gains.",
               "gap-sim-trace"};
  gap::sim_bridge::SimConfig sc;
  app.add_option("task", sc.task, "task name")->required();
  app.add_option("seed", sc.seed, "placement seed")->required();
  app.add_option("placement", sc.placement, "id | ood")->capture_default_str();
  return gap::run_main(app, argc, argv, [&] { return trace(sc, std::getenv("IKG")); });
}
