// Closed loop: gap-sim (MuJoCo) and gap-servo in one process over memq://, in lockstep,
// tracking a scripted chunk sequence. Deterministic: sim time only.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/sim_bridge/tasks.hpp"

#include "gap/sim_bridge/expert.hpp"
#include "servo_sim_rig.hpp"

namespace {

gap::sim_bridge::SimConfig sim_config() {
  gap::sim_bridge::SimConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  c.models_dir = std::string(GAP_SOURCE_DIR) + "/sim_bridge/models";
  c.camera.enabled = false;
  return c;
}

gap::controller::ServoConfig servo_config() {
  gap::controller::ServoConfig c;
  c.robot = std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml";
  return c;
}

}  // namespace

TEST_CASE("closed loop with gap-sim: a scripted chunk sequence is tracked within 5 mm p99", "[integration]") {
  const auto robot = gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml");
  const auto path = gap::testing::pick_and_place_path(0.5);
  const auto r = gap::testing::run_tracking(robot, sim_config(), servo_config(), path);
  std::printf("tracking: %llu ticks, chunks %lld, error mean %.2f mm, p99 %.2f mm, max %.2f mm, "
              "standstill wobble %.4f mm\n",
              static_cast<unsigned long long>(r.ticks), static_cast<long long>(r.chunks), r.mean_error_mm,
              r.percentile(0.99), r.max_error_mm, r.settle_wobble_mm);
  CHECK(r.missing == 0);
  CHECK(r.percentile(0.99) <= 5.0);
  // At standstill (the path ended 0.5 s ago, chunks keep coming): no limit cycle.
  CHECK(r.settle_wobble_mm < 0.1);
}

TEST_CASE("closed loop with gap-sim and the scripted expert: every task succeeds, the tool follows the expert's chunks within 5 mm p99", "[integration]") {
  const auto robot = gap::RobotModel::load(std::string(GAP_SOURCE_DIR) + "/robots/gap6/robot.toml");
  const gap::sim_bridge::ExpertConfig expert_config;
  for (const auto& spec : gap::sim_bridge::task_specs()) {
    auto sc = sim_config();
    sc.task = spec.name;
    sc.seed = 3;
    gap::LcmNode node("memq://");
    gap::sim_bridge::SimNode sim(node, robot, sc);
    gap::controller::ServoNode servo(node, robot, servo_config());
    gap::sim_bridge::ExpertNode expert(node, expert_config);
    // Each chunk as the bench records it: the tool at its observation, then its steps
    // (step i meant for obs + (i + 1) dt); the target at time t is the newest chunk's
    // piecewise-linear path.
    struct Rec {
      int64_t obs = 0;
      int64_t dt_us = 0;
      std::vector<Eigen::Vector3d> p;
    };
    std::vector<Rec> recs;
    double worst_accel_ratio = 0.0, worst_corner_ratio = 0.0, worst_speed = 0.0;
    gap::LatestSubscription<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction);
    chunks.on_message([&](const gap::action_chunk_t& c) {
      Rec r;
      r.obs = c.obs_utime;
      r.dt_us = static_cast<int64_t>(c.dt * 1e6);
      const auto& st = sim.last_state();
      r.p.emplace_back(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
      for (const auto& row : c.position) r.p.emplace_back(row[0], row[1], row[2]);
      // The expert eases in and out: between steps the speed changes by at most ~a dt
      // (1.125 a dt on the last step before a waypoint, from the discrete stopping rule).
      // Its chunks run on through the next waypoints: at a corner the reference stops, so the
      // arriving and the departing step are both slow (<= 1.125 a dt and a dt) but point in
      // different directions.
      for (size_t i = 2; i + 1 < r.p.size(); ++i) {
        const Eigen::Vector3d v0 = (r.p[i] - r.p[i - 1]) / c.dt, v1 = (r.p[i + 1] - r.p[i]) / c.dt;
        const double ratio = (v1 - v0).norm() / (expert_config.acceleration * c.dt);
        const bool straight = v0.dot(v1) >= 0.999 * v0.norm() * v1.norm();
        (straight ? worst_accel_ratio : worst_corner_ratio) = std::max(straight ? worst_accel_ratio : worst_corner_ratio, ratio);
        worst_speed = std::max(worst_speed, v1.norm());
      }
      recs.push_back(std::move(r));
    });
    std::vector<double> servo_mm, chunk_mm;
    bool success = false;
    for (int k = 0; k < 20000 && !success; ++k) {
      REQUIRE(sim.lockstep_tick());
      servo_mm.push_back(servo.core().tracking_error_m() * 1e3);
      const auto& st = sim.last_state();
      const Eigen::Vector3d meas(st.ee_position[0], st.ee_position[1], st.ee_position[2]);
      for (auto it = recs.rbegin(); it != recs.rend(); ++it) {
        const int64_t last = it->obs + it->dt_us * static_cast<int64_t>(it->p.size() - 1);
        if (st.utime < it->obs || st.utime > last || it->p.size() < 2) continue;
        const size_t i = std::min(it->p.size() - 2, static_cast<size_t>((st.utime - it->obs) / it->dt_us));
        const double f = static_cast<double>(st.utime - it->obs - static_cast<int64_t>(i) * it->dt_us) /
                         static_cast<double>(it->dt_us);
        chunk_mm.push_back((meas - (it->p[i] + f * (it->p[i + 1] - it->p[i]))).norm() * 1e3);
        break;
      }
      success = sim.world().success();
    }
    auto p99 = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v.empty() ? 1e9 : v[static_cast<size_t>(0.99 * static_cast<double>(v.size() - 1))];
    };
    const double servo_p99 = p99(servo_mm), chunk_p99 = p99(chunk_mm);
    std::printf("expert %s: success %d after %zu ticks, tool vs command p99 %.2f mm, tool vs chunk targets p99 %.2f mm, "
                "chunk speed max %.3f m/s, speed change / (a dt) max %.3f (at corners %.3f)\n",
                spec.name.c_str(), success ? 1 : 0, servo_mm.size(), servo_p99, chunk_p99, worst_speed,
                worst_accel_ratio, worst_corner_ratio);
    INFO(spec.name);
    CHECK(success);
    CHECK(servo_p99 < 5.0);
    CHECK(chunk_mm.size() > servo_mm.size() / 2);
    CHECK(chunk_p99 < 5.0);
    CHECK(worst_speed <= expert_config.speed + 1e-9);
    CHECK(worst_accel_ratio <= 1.13);
    CHECK(worst_corner_ratio <= 2.13);
    CHECK(servo.core().counters().guard_interventions == 0);
    CHECK(sim.counters().commands_missing == 0);
  }
}
