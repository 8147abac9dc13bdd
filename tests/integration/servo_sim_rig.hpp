#pragma once
// gap-sim + gap-servo in one process over memq://, in lockstep, following a scripted chunk
// stream: what the tracking test and the tracking benchmark share.
#include <gap/action_chunk_t.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/kinematics.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/sim_node.hpp"

namespace gap::testing {

/// A tool path through waypoints at a constant speed (the kind of path a scripted expert
/// publishes); each chunk samples it at obs_utime + (i + 1) dt.
struct ScriptedPath {
  std::vector<Eigen::Vector3d> points;
  std::vector<double> yaw;  ///< tool yaw per waypoint [rad]
  std::vector<double> gripper;
  double speed = 0.15;  ///< [m/s]
  double t0 = 0.0;      ///< [s] sim time the path starts

  /// Position, yaw and gripper at time t [s]. Each segment eases in and out (smoothstep in
  /// time, peak speed 1.5 x `speed`), as a scripted expert that waits for arrival at each
  /// waypoint does: the corner is a stop, not an instantaneous change of direction.
  void at(double t, Eigen::Vector3d* p, double* yw, double* g) const {
    double rem = std::max(0.0, t - t0);
    for (size_t k = 0; k + 1 < points.size(); ++k) {
      const double len = (points[k + 1] - points[k]).norm();
      const double dur = std::max(len / speed, 0.2);
      if (rem <= dur) {
        const double tau = rem / dur;
        const double f = tau * tau * (3.0 - 2.0 * tau);
        *p = points[k] + f * (points[k + 1] - points[k]);
        *yw = yaw[k] + f * (yaw[k + 1] - yaw[k]);
        *g = tau < 1.0 ? gripper[k] : gripper[k + 1];
        return;
      }
      rem -= dur;
    }
    *p = points.back();
    *yw = yaw.back();
    *g = gripper.back();
  }
  double duration() const {
    double total = 0;
    for (size_t k = 0; k + 1 < points.size(); ++k) total += std::max((points[k + 1] - points[k]).norm() / speed, 0.2);
    return total;
  }
};

/// Tool pointing down, rotated by yaw about the base z axis.
inline Eigen::Quaterniond tool_down(double yaw) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())) *
         Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()));  // gap6 at q = 0
}

/// A typical manipulation path from the home pose: over, down, up, across, down, home.
inline ScriptedPath pick_and_place_path(double t0) {
  ScriptedPath p;
  p.t0 = t0;
  p.points = {{0.30, 0.00, 0.35}, {0.45, 0.12, 0.30}, {0.45, 0.12, 0.12}, {0.45, 0.12, 0.25},
              {0.35, -0.15, 0.25}, {0.35, -0.15, 0.10}, {0.30, 0.00, 0.35}};
  p.yaw = {0.0, 0.3, 0.3, 0.3, -0.4, -0.4, 0.0};
  p.gripper = {1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0};
  return p;
}

struct TrackingResult {
  std::vector<double> error_mm;  ///< |measured tool - path| per tick [mm]
  double max_error_mm = 0.0;
  double mean_error_mm = 0.0;
  double settle_wobble_mm = 0.0;  ///< peak-to-peak tool motion over the last 300 ms (standstill)
  /// Exact percentile q in (0, 1] of error_mm.
  double percentile(double q) const {
    if (error_mm.empty()) return 0.0;
    std::vector<double> v = error_mm;
    const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
    std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
    return v[k];
  }
  uint64_t ticks = 0;
  uint64_t missing = 0;
  int64_t chunks = 0;
};

/// Runs the scripted path through gap-sim + gap-servo in lockstep; the chunk publisher
/// behaves like an expert: every 100 ms of sim time it samples the path for the next L steps,
/// stamped with the ARM_STATE it saw (latency `latency_ms` later).
inline TrackingResult run_tracking(const gap::RobotModel& robot, gap::sim_bridge::SimConfig sim_cfg,
                                   gap::controller::ServoConfig servo_cfg, const ScriptedPath& path,
                                   double settle_s = 0.5, int horizon = 9) {
  gap::LcmNode node("memq://");
  gap::sim_bridge::SimNode sim(node, robot, sim_cfg);
  gap::controller::ServoNode servo(node, robot, servo_cfg);
  gap::Publisher<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 16384);
  gap::action_chunk_t c;
  c.horizon = horizon;
  c.dt = 0.1;
  c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
  c.session = 42;
  c.source = "scripted";
  c.num_joints = 0;
  c.position.assign(static_cast<size_t>(horizon), std::vector<double>(3, 0.0));
  c.orientation.assign(static_cast<size_t>(horizon), std::vector<double>(4, 0.0));
  c.gripper.assign(static_cast<size_t>(horizon), 1.0);
  TrackingResult r;
  double sum = 0;
  int settle_n = 0;
  Eigen::Vector3d lo = Eigen::Vector3d::Zero(), hi = Eigen::Vector3d::Zero();
  const double t_end = path.t0 + path.duration() + settle_s;
  for (int k = 0;; ++k) {
    sim.publish();
    const gap::arm_state_t& s = sim.last_state();
    const double t = static_cast<double>(s.utime) * 1e-6;
    if (t > t_end) break;
    if (k % 100 == 0 && t >= path.t0 - 0.1) {
      c.obs_utime = s.utime;
      c.utime = s.utime;
      for (int i = 0; i < horizon; ++i) {
        Eigen::Vector3d p;
        double yw = 0, g = 1;
        path.at(t + 0.1 * (i + 1), &p, &yw, &g);
        const auto ii = static_cast<size_t>(i);
        c.position[ii] = {p.x(), p.y(), p.z()};
        const Eigen::Quaterniond q = tool_down(yw);
        c.orientation[ii] = {q.w(), q.x(), q.y(), q.z()};
        c.gripper[ii] = g;
      }
      chunks.publish(&c);
      ++r.chunks;
    }
    for (int pump = 0; pump < 8 && !sim.command_ready(); ++pump) node.handle_pending();
    if (!sim.command_ready()) ++r.missing;
    sim.advance();
    if (t >= path.t0) {
      Eigen::Vector3d p;
      double yw = 0, g = 1;
      path.at(t, &p, &yw, &g);
      const Eigen::Vector3d meas(s.ee_position[0], s.ee_position[1], s.ee_position[2]);
      const double e = (meas - p).norm() * 1e3;
      r.error_mm.push_back(e);
      if (t > t_end - 0.3) {
        if (settle_n++ == 0) lo = hi = meas;
        lo = lo.cwiseMin(meas);
        hi = hi.cwiseMax(meas);
      }
      r.max_error_mm = std::max(r.max_error_mm, e);
      sum += e;
      ++r.ticks;
    }
  }
  r.mean_error_mm = r.ticks > 0 ? sum / static_cast<double>(r.ticks) : 0.0;
  r.settle_wobble_mm = (hi - lo).norm() * 1e3;
  return r;
}

}  // namespace gap::testing
