// Scripted experts through the real servo, in lockstep: a few seeds per task (the 100-seed
// figure is in gap-bench sim), logs readable with lcm::LogFile, summary.json.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/expert_phase_t.hpp>
#include <Eigen/Core>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/collect.hpp"
#include "sim_test_util.hpp"

namespace fs = std::filesystem;

namespace {
gap::sim_bridge::CollectSummary collect(const std::string& task, int episodes, int64_t seed, bool logs,
                                 const std::string& dir, const std::string& placement = "id") {
  const auto robot = gap::sim_bridge::testing::robot();
  auto sim = gap::sim_bridge::testing::config();
  gap::controller::ServoConfig servo;
  servo.robot = sim.robot;
  gap::sim_bridge::ExpertConfig expert;
  gap::sim_bridge::CollectConfig c;
  c.task = task;
  c.episodes = episodes;
  c.seed = seed;
  c.out_dir = dir;
  c.write_logs = logs;
  c.placement = placement;
  gap::sim_bridge::Collector collector(robot, sim, servo, expert, c);
  return collector.run();
}
std::string temp_dir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("gap_sim_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p.string();
}
}  // namespace

TEST_CASE("expert succeeds on every task over a few in-distribution seeds") {
  for (const auto& task : gap::sim_bridge::task_specs()) {
    const std::string dir = temp_dir(task.name);
    const auto s = collect(task.name, 3, 1000, false, dir);
    INFO(task.name << ": " << gap::sim_bridge::summary_json(s));
    CHECK(s.success_rate == 1.0);
    for (const auto& e : s.episodes) CHECK(e.duration_s < task.time_limit_s);
    fs::remove_all(dir);
  }
}

TEST_CASE("gap-collect writes one readable LCM log per episode with EPISODE events and summary.json") {
  const std::string dir = temp_dir("logs");
  const auto s = collect("pick_place", 2, 7, true, dir);
  REQUIRE(s.episodes.size() == 2);
  std::ifstream in(fs::path(dir) / "summary.json");
  const auto j = nlohmann::json::parse(in);
  CHECK(j["episodes"].size() == 2);
  CHECK(j["episodes"][0]["task"] == "pick_place");
  CHECK(j["episodes"][1]["seed"] == 8);
  CHECK(j["success_rate"].get<double>() == s.success_rate);
  for (const auto& e : s.episodes) {
    lcm::LogFile log((fs::path(dir) / e.log_file).string(), "r");
    REQUIRE(log.good());
    std::map<std::string, int> counts;
    std::vector<gap::episode_t> episodes;
    std::set<std::string> phases;
    int64_t last_ts = INT64_MIN;
    bool monotonic = true;
    for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
      ++counts[ev->channel];
      monotonic = monotonic && ev->timestamp >= last_ts;
      last_ts = ev->timestamp;
      if (ev->channel == "EPISODE") {
        gap::episode_t m;
        REQUIRE(m.decode(ev->data, 0, ev->datalen) >= 0);
        episodes.push_back(m);
      }
      if (ev->channel == "EXPERT_PHASE") {
        gap::expert_phase_t m;
        REQUIRE(m.decode(ev->data, 0, ev->datalen) >= 0);
        phases.insert(m.phase_name);
      }
    }
    CHECK(monotonic);
    for (const char* ch : {"ARM_STATE", "ARM_COMMAND", "SIM_TASK", "POLICY_ACTION", "EXPERT_PHASE", "SERVO_STATUS"}) {
      CHECK(counts[ch] > 0);
    }
    CHECK(counts["ARM_STATE"] == e.ticks);
    CHECK(counts["POLICY_ACTION"] == e.steps);
    REQUIRE(episodes.size() == 2);
    CHECK(episodes[0].event == +gap::episode_t::EVENT_START);
    CHECK(episodes[1].event == +gap::episode_t::EVENT_STOP);
    CHECK(episodes[1].success == e.success);
    CHECK(phases.count("locate") == 1);
    CHECK(phases.count("place") == 1);
  }
  fs::remove_all(dir);
}

namespace {
std::vector<std::vector<uint8_t>> arm_states(const std::string& path) {
  lcm::LogFile log(path, "r");
  std::vector<std::vector<uint8_t>> out;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    if (ev->channel != "ARM_STATE") continue;
    const auto* p = static_cast<const uint8_t*>(ev->data);
    out.emplace_back(p, p + ev->datalen);
  }
  return out;
}
}  // namespace

TEST_CASE("the whole lockstep stack is deterministic: same seed gives bit-identical ARM_STATE logs") {
  const std::string a = temp_dir("det_a"), b = temp_dir("det_b");
  const auto sa = collect("threading", 1, 21, true, a);
  const auto sb = collect("threading", 1, 21, true, b);
  const auto la = arm_states((fs::path(a) / sa.episodes[0].log_file).string());
  const auto lb = arm_states((fs::path(b) / sb.episodes[0].log_file).string());
  REQUIRE(la.size() > 1000);
  CHECK(la == lb);
  fs::remove_all(a);
  fs::remove_all(b);
}

TEST_CASE("expert noise gives different but still successful demonstrations") {
  const auto robot = gap::sim_bridge::testing::robot();
  auto run = [&](double noise, int64_t noise_seed) {
    gap::LcmNode node("memq://");
    auto sc = gap::sim_bridge::testing::config();
    sc.task = "pick_place";
    sc.seed = 2;
    gap::sim_bridge::SimNode sim(node, robot, sc);
    gap::controller::ServoConfig vc;
    vc.robot = sc.robot;
    gap::controller::ServoNode servo(node, robot, vc);
    gap::sim_bridge::ExpertConfig ec;
    ec.noise_std = noise;
    ec.noise_seed = noise_seed;
    gap::sim_bridge::ExpertNode expert(node, ec);
    std::vector<double> path;
    while (!sim.world().success() && sim.world().elapsed_s() < 20.0) {
      sim.lockstep_tick();
      if (sim.state_seq() % 500 == 0) path.push_back(sim.last_state().ee_position[1]);
    }
    return std::make_pair(sim.world().success(), path);
  };
  const auto plain = run(0.0, 0);
  const auto noisy1 = run(0.01, 1);
  const auto noisy2 = run(0.01, 2);
  CHECK(plain.first);
  CHECK(noisy1.first);
  CHECK(noisy2.first);
  CHECK(noisy1.second != plain.second);
  CHECK(noisy1.second != noisy2.second);
}

namespace {
struct ChunkRec {
  gap::action_chunk_t chunk;
  int phase = -1;  // EXPERT_PHASE at the chunk's tick
};
// Chunks of one channel from a collected log, with the expert phase of their tick.
std::vector<ChunkRec> chunks(const std::string& path, const std::string& channel) {
  lcm::LogFile log(path, "r");
  std::vector<ChunkRec> out;
  int phase = -1;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    if (ev->channel == "EXPERT_PHASE") {
      gap::expert_phase_t m;
      REQUIRE(m.decode(ev->data, 0, ev->datalen) >= 0);
      phase = m.phase_index;
      if (!out.empty() && out.back().chunk.obs_utime == m.utime) out.back().phase = phase;
    }
    if (ev->channel != channel) continue;
    ChunkRec r;
    REQUIRE(r.chunk.decode(ev->data, 0, ev->datalen) >= 0);
    r.phase = phase;
    out.push_back(r);
  }
  return out;
}
gap::sim_bridge::CollectSummary collect_dart(double dart, int64_t seed, const std::string& dir,
                                      bool time_consistent = true) {
  const auto robot = gap::sim_bridge::testing::robot();
  auto sim = gap::sim_bridge::testing::config();
  gap::controller::ServoConfig servo;
  servo.robot = sim.robot;
  gap::sim_bridge::CollectConfig c;
  c.task = "pick_place";
  c.episodes = 1;
  c.seed = seed;
  c.out_dir = dir;
  c.dart_std = dart;
  gap::sim_bridge::ExpertConfig e;
  e.time_consistent = time_consistent;
  gap::sim_bridge::Collector collector(robot, sim, servo, e, c);
  return collector.run();
}
}  // namespace

TEST_CASE("DART collection: the arm runs a shifted chunk, the clean chunk is the label on EXPERT_ACTION") {
  const std::string dir = temp_dir("dart");
  const double sigma = 0.01;
  const auto s = collect_dart(sigma, 31, dir);
  REQUIRE(s.episodes.size() == 1);
  CHECK(s.episodes[0].success);
  const std::string log = (fs::path(dir) / s.episodes[0].log_file).string();
  const auto executed = chunks(log, "POLICY_ACTION");
  const auto labels = chunks(log, "EXPERT_ACTION");
  REQUIRE(executed.size() == labels.size());
  REQUIRE(executed.size() > 30);
  double largest = 0.0, at_contact = 0.0;
  int shifted = 0;
  for (size_t i = 0; i < executed.size(); ++i) {
    const auto& e = executed[i].chunk;
    const auto& l = labels[i].chunk;
    REQUIRE(e.obs_utime == l.obs_utime);
    REQUIRE(e.horizon == l.horizon);
    // One offset for the whole chunk; orientation and gripper untouched.
    double off[3];
    for (int k = 0; k < 3; ++k) off[k] = e.position[0][static_cast<size_t>(k)] - l.position[0][static_cast<size_t>(k)];
    for (int j = 0; j < e.horizon; ++j) {
      const auto sj = static_cast<size_t>(j);
      for (int k = 0; k < 3; ++k)
        CHECK(e.position[sj][static_cast<size_t>(k)] - l.position[sj][static_cast<size_t>(k)] == Approx(off[k]).margin(1e-12));
      CHECK(e.orientation[sj] == l.orientation[sj]);
      CHECK(e.gripper[sj] == l.gripper[sj]);
    }
    const double n = std::sqrt(off[0] * off[0] + off[1] * off[1] + off[2] * off[2]);
    largest = std::max(largest, n);
    shifted += n > 1e-4 ? 1 : 0;
    if (executed[i].phase == 2) at_contact = std::max(at_contact, n);  // grasp: the gripper closes
  }
  CHECK(shifted > static_cast<int>(executed.size()) / 4);  // noise in free space
  CHECK(largest < 5 * sigma);
  CHECK(at_contact < 1e-3);  // decayed before the precise waypoints
  // Deterministic: the same seed gives the same executed chunks.
  const std::string dir2 = temp_dir("dart2");
  const auto s2 = collect_dart(sigma, 31, dir2);
  const auto again = chunks((fs::path(dir2) / s2.episodes[0].log_file).string(), "POLICY_ACTION");
  REQUIRE(again.size() == executed.size());
  for (size_t i = 0; i < again.size(); ++i) CHECK(again[i].chunk.position == executed[i].chunk.position);
  // Without noise there is no second stream.
  const std::string dir3 = temp_dir("dart0");
  const auto s3 = collect_dart(0.0, 31, dir3);
  CHECK(chunks((fs::path(dir3) / s3.episodes[0].log_file).string(), "EXPERT_ACTION").empty());
  for (const auto& d : {dir, dir2, dir3}) fs::remove_all(d);
}

TEST_CASE("expert chunks are time-consistent: they say what the expert will do") {
  // A chunk used as a label should be what the tool then does: step j (meant for
  // obs + (j + 1) dt) against the measured tool at that time. A chunk that held at the
  // current waypoint until the next plan was off by the whole next segment near every
  // waypoint; one that runs on through the next waypoints is off only by the arm's lag
  // (and the expert's waits for it).
  auto measure = [](bool time_consistent) {
    const std::string dir = temp_dir(time_consistent ? "consistent" : "holding");
    const auto s = collect_dart(0.0, 32, dir, time_consistent);
    REQUIRE(s.episodes[0].success);
    const std::string path = (fs::path(dir) / s.episodes[0].log_file).string();
    const auto c = chunks(path, "POLICY_ACTION");
    std::map<int64_t, Eigen::Vector3d> tool;
    lcm::LogFile log(path, "r");
    for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
      if (ev->channel != "ARM_STATE") continue;
      gap::arm_state_t m;
      REQUIRE(m.decode(ev->data, 0, ev->datalen) >= 0);
      tool[m.utime] = Eigen::Vector3d(m.ee_position[0], m.ee_position[1], m.ee_position[2]);
    }
    double sum = 0.0, consecutive = 0.0;
    int n = 0;
    for (size_t i = 0; i + 1 < c.size(); ++i) {
      const auto& a = c[i].chunk;
      const auto dt = static_cast<int64_t>(std::llround(a.dt * 1e6));
      double err = 0.0;
      bool complete = true;
      for (int j = 0; j < a.horizon && complete; ++j) {
        const auto it = tool.find(a.obs_utime + (j + 1) * dt);
        complete = it != tool.end();
        if (complete) {
          const auto& p = a.position[static_cast<size_t>(j)];
          err += (Eigen::Vector3d(p[0], p[1], p[2]) - it->second).norm() / a.horizon;
        }
      }
      if (!complete) continue;
      double worst = 0.0;  // step j + 1 of this chunk against step j of the next one
      for (int j = 0; j + 1 < a.horizon; ++j)
        for (size_t k = 0; k < 3; ++k)
          worst = std::max(worst, std::abs(a.position[static_cast<size_t>(j + 1)][k] -
                                           c[i + 1].chunk.position[static_cast<size_t>(j)][k]));
      sum += err;
      consecutive += worst;
      ++n;
    }
    fs::remove_all(dir);
    REQUIRE(n > 30);
    return std::make_pair(sum / n, consecutive / n);
  };
  const auto now = measure(true), holding = measure(false);
  INFO("chunk vs what the tool then did, mean: " << now.first * 1e3 << " mm (holding at the current waypoint: "
                                                  << holding.first * 1e3 << " mm); consecutive chunks disagree by "
                                                  << now.second * 1e3 << " mm (" << holding.second * 1e3 << " mm)");
  CHECK(now.first < 0.6 * holding.first);
  CHECK(now.first < 0.006);
  CHECK(now.second < 0.6 * holding.second);
}
