// gap-bench sim: lockstep real-time factors (with and without cameras), ms per rendered
// frame, physics steps per second, and scripted-expert success over N seeds per task.
// Prints one JSON object. Wall-clock numbers depend on the machine's load: CPU time of this
// process is reported beside them.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "gap/common/app.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/collect.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace {

double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
double cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

gap::controller::ServoConfig servo_config() {
  return gap::controller::ServoConfig{};  // gap-servo's defaults, as gap-collect uses them
}

/// The whole lockstep stack (sim + servo + expert over memq) for `sim_seconds` of one task.
nlohmann::json stack_rtf(const gap::RobotModel& robot, const std::string& task, double sim_seconds, bool cameras) {
  gap::sim_bridge::SimConfig sc;
  sc.task = task;
  sc.camera.enabled = cameras;
  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sc, cameras ? gap::sim_bridge::osmesa_context_factory() : gap::sim_bridge::GlContextFactory{});
  gap::controller::ServoNode servo(node, robot, servo_config());
  gap::sim_bridge::ExpertNode expert(node, gap::sim_bridge::ExpertConfig{});
  const int64_t ticks = static_cast<int64_t>(sim_seconds * 1000.0);
  uint64_t seed = 0;
  for (int k = 0; k < 200; ++k) sim.lockstep_tick();  // warm-up: GL context, first frames, buffers
  const uint64_t frames0 = sim.counters().frames_published;
  const double w0 = wall_s(), c0 = cpu_s();
  for (int64_t k = 0; k < ticks; ++k) {
    sim.lockstep_tick();
    // Keep the arm busy: a new episode whenever one ends.
    if (sim.world().success() || sim.world().elapsed_s() >= sim.world().task().time_limit_s) {
      gap::sim_bridge::ResetRequest r;
      r.task = task;
      r.seed = ++seed;
      sim.reset(r);
    }
  }
  const double wall = wall_s() - w0, cpu = cpu_s() - c0;
  return {{"sim_s", sim_seconds}, {"wall_s", wall}, {"cpu_s", cpu}, {"rtf_wall", sim_seconds / wall},
          {"rtf_cpu", sim_seconds / cpu}, {"frames", sim.counters().frames_published - frames0}};
}

/// A position command to a fixed pose of the 6 joints, gripper half open.
gap::arm_command_t position_command() {
  gap::arm_command_t c{};
  c.mode = gap::arm_command_t::MODE_POSITION;
  c.num_joints = 6;
  c.q = {0.2, 0.3, 0.2, 0, 0.3, 0};
  c.dq.assign(6, 0);
  c.tau.assign(6, 0);
  c.kp.assign(6, 0);
  c.kd.assign(6, 0);
  c.gripper = 0.5;
  return c;
}

/// The sim alone in lockstep over memq: a minimal answerer returns one position command per
/// state (what the sim itself costs, without the servo's IK and the expert).
class Answerer {
 public:
  explicit Answerer(gap::LcmNode& node) : pub_(node, "ARM_COMMAND"), sub_(node, "ARM_STATE") {
    sub_.on_message([this](const gap::arm_state_t& s) {
      cmd_.state_seq = s.seq;
      cmd_.utime = s.utime;
      const double t = static_cast<double>(s.utime) * 1e-6;
      cmd_.q[0] = 0.3 * std::sin(t);
      cmd_.gripper = 0.5 + 0.5 * std::sin(2 * t);
      pub_.publish(&cmd_);
    });
  }

 private:
  gap::Publisher<gap::arm_command_t> pub_;
  gap::LatestSubscription<gap::arm_state_t> sub_;
  gap::arm_command_t cmd_ = position_command();
};

nlohmann::json sim_only_rtf(const gap::RobotModel& robot, const std::string& task, double sim_seconds) {
  gap::sim_bridge::SimConfig sc;
  sc.task = task;
  sc.camera.enabled = false;
  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sc);
  Answerer answerer(node);
  const int64_t ticks = static_cast<int64_t>(sim_seconds * 1000.0);
  const double w0 = wall_s(), c0 = cpu_s();
  for (int64_t k = 0; k < ticks; ++k) sim.lockstep_tick();
  const double wall = wall_s() - w0, cpu = cpu_s() - c0;
  return {{"sim_s", sim_seconds}, {"wall_s", wall}, {"cpu_s", cpu}, {"rtf_wall", sim_seconds / wall},
          {"rtf_cpu", sim_seconds / cpu}, {"missing_answers", sim.counters().commands_missing}};
}

/// Physics alone: SimWorld::step() in position mode, steps per CPU-second per task.
nlohmann::json physics_steps_per_s(const gap::RobotModel& robot) {
  gap::sim_bridge::SimWorld world(robot, gap::sim_bridge::default_models_dir());
  nlohmann::json phys;
  for (const auto& t : gap::sim_bridge::task_specs()) {
    gap::sim_bridge::ResetRequest r;
    r.task = t.name;
    world.reset(r);
    const gap::arm_command_t c = position_command();
    gap::arm_state_t st{};
    const int n = 20000;
    const double c0 = cpu_s();
    for (int k = 0; k < n; ++k) {
      world.set_command(c);
      world.step();
      world.fill_arm_state(&st);
    }
    phys[t.name] = static_cast<double>(n) / (cpu_s() - c0);
  }
  return phys;
}

/// Rendering: ms per 128x128 frame (OSMesa).
nlohmann::json render_ms_per_frame(const gap::RobotModel& robot) {
  gap::sim_bridge::SimWorld world(robot, gap::sim_bridge::default_models_dir());
  gap::sim_bridge::CameraConfig cc;
  gap::sim_bridge::CameraRig rig(cc, gap::sim_bridge::osmesa_context_factory());
  gap::image_t img;
  rig.render(world, 0, &img);  // first frame uploads the model
  const int n = 100;
  const double w0 = wall_s(), c0 = cpu_s();
  for (int k = 0; k < n; ++k) rig.render(world, k % 2, &img);
  return {{"wall", 1e3 * (wall_s() - w0) / n}, {"cpu", 1e3 * (cpu_s() - c0) / n}, {"backend", rig.backend()}};
}

/// The scripted expert's success on in-distribution seeds 0..seeds-1 of one task.
nlohmann::json expert_success(const gap::RobotModel& robot, const std::string& task, int seeds) {
  gap::sim_bridge::SimConfig sc;
  sc.camera.enabled = false;
  gap::sim_bridge::CollectConfig cc;
  cc.task = task;
  cc.episodes = seeds;
  cc.seed = 0;
  cc.write_logs = false;
  cc.out_dir = "/tmp/gap_bench_sim_" + task;
  gap::sim_bridge::Collector collector(robot, sc, servo_config(), gap::sim_bridge::ExpertConfig{}, cc);
  const auto s = collector.run();
  double mean_duration = 0;
  nlohmann::json failed = nlohmann::json::array();
  for (const auto& e : s.episodes) {
    mean_duration += e.duration_s / static_cast<double>(s.episodes.size());
    if (!e.success) failed.push_back(e.placement_seed);
  }
  return {{"episodes", s.episodes.size()}, {"success_rate", s.success_rate},
          {"mean_duration_s", mean_duration}, {"failed_seeds", failed}, {"wall_s", s.wall_s}};
}

struct Options {
  int seeds = 100;
  double sim_seconds = 20.0;
  std::string only;  // empty: every task
};

/// Per task: the real-time factors (sim alone, the stack without and with cameras) and the
/// expert's success, with the worst task's factors.
void per_task_sections(const gap::RobotModel& robot, const Options& o, nlohmann::json& out) {
  nlohmann::json rtf, rtf_cam, success, rtf_sim;
  double min_rtf = 1e9, min_rtf_cam = 1e9, min_rtf_sim = 1e9;
  for (const auto& t : gap::sim_bridge::task_specs()) {
    if (!o.only.empty() && t.name != o.only) continue;
    rtf_sim[t.name] = sim_only_rtf(robot, t.name, o.sim_seconds);
    min_rtf_sim = std::min(min_rtf_sim, rtf_sim[t.name]["rtf_wall"].get<double>());
    rtf[t.name] = stack_rtf(robot, t.name, o.sim_seconds, false);
    rtf_cam[t.name] = stack_rtf(robot, t.name, o.sim_seconds / 2, true);
    min_rtf = std::min(min_rtf, rtf[t.name]["rtf_wall"].get<double>());
    min_rtf_cam = std::min(min_rtf_cam, rtf_cam[t.name]["rtf_wall"].get<double>());
    if (o.seeds > 0) success[t.name] = expert_success(robot, t.name, o.seeds);
  }
  out["lockstep_sim_only_no_render"] = rtf_sim;
  out["min_rtf_sim_only_no_render"] = min_rtf_sim;
  out["lockstep_stack_no_render"] = rtf;
  out["lockstep_stack_cameras_128_10hz"] = rtf_cam;
  out["min_rtf_no_render"] = min_rtf;
  out["min_rtf_cameras"] = min_rtf_cam;
  if (o.seeds > 0) out["expert_success_id"] = success;
}

int run_bench(const Options& o) {
  gap::set_log_level(gap::LogLevel::kWarn);
  const gap::RobotModel robot = gap::RobotModel::load(gap::default_robot_path());
  nlohmann::json out;
  out["benchmark"] = "sim";
  out["machine_note"] = "wall-clock on a shared 2-core VM; cpu = this process's CPU time";
  out["physics_steps_per_s_cpu"] = physics_steps_per_s(robot);
  out["render_ms_per_frame_128"] = render_ms_per_frame(robot);
  per_task_sections(robot, o, out);
  out["targets"] = {{"rtf_no_render", 20}, {"rtf_cameras", 3}, {"expert_success", 0.95}};
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench sim: gap-sim performance and scripted-expert success", "gap-bench sim"};
  Options o;
  app.add_option("--seeds", o.seeds, "expert episodes per task (in-distribution seeds 0..N-1)");
  app.add_option("--sim-seconds", o.sim_seconds, "simulated seconds per real-time-factor measurement");
  app.add_option("--task", o.only, "only this task");
  return gap::run_main(app, argc, argv, [&] { return run_bench(o); });
}
