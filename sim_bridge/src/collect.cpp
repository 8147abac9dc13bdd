#include "gap/sim_bridge/collect.hpp"

#include "gap/sim_bridge/bus_log.hpp"

#include <gap/episode_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include <gap/sim_control_t.hpp>
#include <gap/sim_task_t.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <thread>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>

#include "gap/common/app.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/controller/servo_node.hpp"

namespace gap::sim_bridge {

void CollectConfig::bind(gap::ConfigSchema& s) {
  std::vector<std::string> names;
  for (const auto& t : task_specs()) names.push_back(t.name);
  s.add("collect.task", &task, names, "task to demonstrate");
  s.add("collect.episodes", &episodes, 1, 1000000, "number of episodes");
  s.add("collect.out_dir", &out_dir, {}, "output directory (logs + summary.json)");
  s.add("collect.placement", &placement, {"id", "ood"}, "placement distribution");
  s.add("collect.perturbation", &perturbation, {"", "none", "table-color", "object-color", "lighting"},
        "visual perturbation");
  s.add("collect.seed", &seed, 0, INT64_MAX / 2, "seed of the first episode (episode i: seed + i)");
  s.add("collect.write_logs", &write_logs, "write one LCM log per episode");
  s.add("collect.settle_s", &settle_s, 0.0, 10.0, "sim time recorded after success before EPISODE stop");
  s.add("collect.dart_std", &dart_std, -1.0, 0.1,
        "expert execution noise [m] (DART, clean labels on EXPERT_ACTION); -1: the task's default, 0: off");
}


struct Collector::Impl {
  Impl(const gap::RobotModel& r, const SimConfig& s, const gap::controller::ServoConfig& v, const ExpertConfig& e,
       const CollectConfig& c)
      : robot(r), sim_cfg(s), servo_cfg(v), expert_cfg(e), cfg(c) {}
  gap::RobotModel robot;
  SimConfig sim_cfg;
  gap::controller::ServoConfig servo_cfg;
  ExpertConfig expert_cfg;
  CollectConfig cfg;
  gap::LcmNode node{"memq://"};
  std::unique_ptr<SimNode> sim;
  std::unique_ptr<BusLogWriter> log;
  std::unique_ptr<gap::Publisher<gap::episode_t>> episode_pub;
  Placement placement = Placement::kInDistribution;
  Perturbation perturbation = Perturbation::kNone;
};

Collector::Collector(const gap::RobotModel& robot, const SimConfig& sim, const gap::controller::ServoConfig& servo,
                     const ExpertConfig& expert, const CollectConfig& collect, GlContextFactory gl)
    : impl_(std::make_unique<Impl>(robot, sim, servo, expert, collect)) {
  Impl& m = *impl_;
  const auto p = parse_placement(collect.placement);
  const auto q = parse_perturbation(collect.perturbation);
  if (!p) throw gap::ConfigError("config", "collect.placement", "must be id or ood");
  if (!q) throw gap::ConfigError("config", "collect.perturbation", "unknown perturbation");
  if (find_task(collect.task) == nullptr) throw gap::ConfigError("config", "collect.task", "unknown task");
  m.placement = *p;
  m.perturbation = *q;
  m.expert_cfg.dart_std = collect.dart_std >= 0 ? collect.dart_std : find_task(collect.task)->dart_std;
  m.sim_cfg.clock = "lockstep";
  m.sim_cfg.task = collect.task;
  m.sim = std::make_unique<SimNode>(m.node, m.robot, m.sim_cfg, std::move(gl));
  m.episode_pub = std::make_unique<gap::Publisher<gap::episode_t>>(m.node, gap::channels::kEpisode);
  std::filesystem::create_directories(collect.out_dir);
  if (collect.write_logs) m.log = std::make_unique<BusLogWriter>(m.node);
}

Collector::~Collector() = default;

EpisodeResult Collector::run_episode(int64_t index, int64_t seed) {
  Impl& m = *impl_;
  EpisodeResult r;
  r.episode = index;
  r.task = m.cfg.task;
  r.seed = seed;
  r.placement = placement_name(m.placement);
  r.perturbation = perturbation_name(m.perturbation);
  if (m.log) {
    char name[64];
    std::snprintf(name, sizeof(name), "episode_%05lld.lcmlog", static_cast<long long>(index));
    r.log_file = name;
    m.log->open((std::filesystem::path(m.cfg.out_dir) / name).string());
  }
  ResetRequest req;
  req.task = m.cfg.task;
  req.seed = static_cast<uint64_t>(seed);
  req.placement = m.placement;
  req.perturbation = m.perturbation;
  m.sim->reset(req);
  // Fresh servo and expert per episode: no state leaks from one episode into the next.
  auto servo = std::make_unique<gap::controller::ServoNode>(m.node, m.robot, m.servo_cfg);
  auto expert = std::make_unique<ExpertNode>(m.node, m.expert_cfg);

  SimWorld& world = m.sim->world();
  const int64_t start_us = world.time_us();
  gap::episode_t ev{};
  ev.utime = start_us;
  ev.event = gap::episode_t::EVENT_START;
  ev.episode = index;
  ev.task = r.task;
  ev.seed = seed;
  ev.placement = r.placement;
  ev.perturbation = r.perturbation;
  if (m.log) m.log->set_time(start_us);
  m.episode_pub->publish(&ev);
  m.node.handle_pending();

  const double limit = world.task().time_limit_s;
  int64_t success_us = -1;
  while (true) {
    if (m.log) m.log->set_time(world.time_us());
    m.sim->lockstep_tick();
    ++r.ticks;
    if (success_us < 0 && world.success()) success_us = world.time_us();
    if (success_us >= 0 && static_cast<double>(world.time_us() - success_us) * 1e-6 >= m.cfg.settle_s) break;
    if (world.elapsed_s() >= limit) break;
  }
  r.success = success_us >= 0;
  r.duration_s = static_cast<double>((r.success ? success_us : world.time_us()) - start_us) * 1e-6;
  r.steps = expert->chunks_this_episode();
  ev.utime = world.time_us();
  ev.event = gap::episode_t::EVENT_STOP;
  ev.success = r.success;
  ev.duration_s = r.duration_s;
  ev.steps = static_cast<int32_t>(r.steps);
  if (m.log) m.log->set_time(world.time_us());
  m.episode_pub->publish(&ev);
  m.node.handle_pending();
  expert.reset();
  servo.reset();
  if (m.log) m.log->close();
  return r;
}

CollectSummary Collector::run() {
  Impl& m = *impl_;
  CollectSummary s;
  const auto t0 = std::chrono::steady_clock::now();
  int64_t ok = 0;
  for (int64_t i = 0; i < m.cfg.episodes; ++i) {
    s.episodes.push_back(run_episode(i, m.cfg.seed + i));
    const auto& e = s.episodes.back();
    ok += e.success ? 1 : 0;
    GAP_LOG_INFO("episode %lld seed %lld: %s in %.2f s (%lld steps)", static_cast<long long>(i),
                 static_cast<long long>(e.seed), e.success ? "success" : "FAILED", e.duration_s,
                 static_cast<long long>(e.steps));
  }
  s.success_rate = s.episodes.empty() ? 0.0 : static_cast<double>(ok) / static_cast<double>(s.episodes.size());
  s.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::ofstream out(std::filesystem::path(m.cfg.out_dir) / "summary.json");
  out << summary_json(s) << "\n";
  if (!out) throw std::runtime_error("cannot write " + m.cfg.out_dir + "/summary.json");
  return s;
}

namespace {

/// lcm-logger as a child process; SIGINT makes it close the log cleanly.
class LoggerProcess {
 public:
  LoggerProcess(const std::string& exe, const std::string& url, const std::string& path)
      : child_(gap::ChildSpec{{exe, "--lcm-url=" + url, "--quiet", "--force", path}, {}, false, 0, "", -1, false}) {}
  ~LoggerProcess() { child_.stop(SIGINT, 30.0); }

 private:
  gap::ChildProcess child_;
};

}  // namespace

struct LiveEpisodes::Impl {
  explicit Impl(gap::LcmNode& n)
      : node(n), control(n, gap::channels::kSimControl), episodes(n, gap::channels::kEpisode),
        task_sub(n, gap::channels::kSimTask) {}
  gap::LcmNode& node;
  gap::Publisher<gap::sim_control_t> control;
  gap::Publisher<gap::episode_t> episodes;
  gap::LatestSubscription<gap::sim_task_t> task_sub;
};

LiveEpisodes::LiveEpisodes(gap::LcmNode& node) : impl_(std::make_unique<Impl>(node)) {}
LiveEpisodes::~LiveEpisodes() = default;

EpisodeResult LiveEpisodes::run(const Request& q, const std::function<int64_t()>& steps,
                                const std::function<void()>& poll) {
  Impl& m = *impl_;
  const TaskSpec* spec = find_task(q.task);
  if (spec == nullptr) throw gap::ConfigError("live episode", "task", "unknown task '" + q.task + "'");
  const auto placement = parse_placement(q.placement);
  const auto perturbation = parse_perturbation(q.perturbation);
  if (!placement || !perturbation) throw gap::ConfigError("live episode", "placement", "bad placement or perturbation");
  const double limit = q.time_limit_s > 0 ? q.time_limit_s : spec->time_limit_s;
  using Clock = std::chrono::steady_clock;
  auto poll_for = [&](int ms) {
    m.node.handle_for(ms);
    if (poll) poll();
  };
  EpisodeResult r;
  r.episode = q.index;
  r.task = q.task;
  r.seed = q.seed;
  r.placement = placement_name(*placement);
  r.perturbation = perturbation_name(*perturbation);
  gap::sim_control_t c{};
  c.command = gap::sim_control_t::COMMAND_RESET;
  c.task = q.task;
  c.seed = r.seed;
  c.placement = r.placement;
  c.perturbation = r.perturbation;
  m.control.publish(&c);
  // Wait for the new episode's first SIM_TASK.
  const auto reset_deadline = Clock::now() + std::chrono::duration<double>(q.reset_timeout_s);
  const gap::sim_task_t* t = nullptr;
  while (true) {
    poll_for(50);
    t = m.task_sub.latest();
    if (t != nullptr && t->task == q.task && t->seed == r.seed && t->elapsed_s < 0.5) break;
    if (Clock::now() > reset_deadline) throw std::runtime_error("gap-sim did not answer SIM_CONTROL reset");
  }
  gap::episode_t ev{};
  ev.utime = t->utime;
  ev.event = gap::episode_t::EVENT_START;
  ev.episode = q.index;
  ev.task = r.task;
  ev.seed = r.seed;
  ev.placement = r.placement;
  ev.perturbation = r.perturbation;
  m.episodes.publish(&ev);
  const int64_t start_us = t->utime;
  int64_t end_us = start_us;
  auto heard = Clock::now();
  while (!gap::stop_requested()) {
    poll_for(50);
    if (m.task_sub.take() != nullptr) heard = Clock::now();
    if (std::chrono::duration<double>(Clock::now() - heard).count() > q.silence_timeout_s)
      throw std::runtime_error("gap-sim fell silent (no SIM_TASK for " + std::to_string(q.silence_timeout_s) + " s)");
    t = m.task_sub.latest();
    end_us = t->utime;
    if (t->success) {
      r.success = true;
      break;
    }
    if (t->elapsed_s >= limit) break;
  }
  r.duration_s = static_cast<double>(end_us - start_us) * 1e-6;
  r.steps = steps ? steps() : static_cast<int64_t>(std::llround(r.duration_s * 10.0));  // chunks at 10 Hz
  ev.utime = end_us;
  ev.event = gap::episode_t::EVENT_STOP;
  ev.success = r.success;
  ev.duration_s = r.duration_s;
  ev.steps = static_cast<int32_t>(r.steps);
  m.episodes.publish(&ev);
  return r;
}

CollectSummary run_live_collection(const CollectConfig& cfg, const std::string& lcm_url, const std::string& logger) {
  gap::LcmNode node(lcm_url);
  LiveEpisodes live(node);
  std::filesystem::create_directories(cfg.out_dir);
  if (find_task(cfg.task) == nullptr) throw gap::ConfigError("config", "collect.task", "unknown task");
  if (!parse_placement(cfg.placement) || !parse_perturbation(cfg.perturbation))
    throw gap::ConfigError("config", "collect.placement", "bad placement or perturbation");
  CollectSummary s;
  const auto t0 = std::chrono::steady_clock::now();
  int64_t ok = 0;
  for (int64_t i = 0; i < cfg.episodes && !gap::stop_requested(); ++i) {
    std::unique_ptr<LoggerProcess> log;
    std::string log_file;
    if (!logger.empty() && cfg.write_logs) {
      char name[64];
      std::snprintf(name, sizeof(name), "episode_%05lld.lcmlog", static_cast<long long>(i));
      log_file = name;
      log = std::make_unique<LoggerProcess>(logger, lcm_url, (std::filesystem::path(cfg.out_dir) / name).string());
      std::this_thread::sleep_for(std::chrono::milliseconds(500));  // let it subscribe
    }
    LiveEpisodes::Request q;
    q.index = i;
    q.task = cfg.task;
    q.seed = cfg.seed + i;
    q.placement = cfg.placement;
    q.perturbation = cfg.perturbation;
    EpisodeResult r = live.run(q);
    r.log_file = log_file;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the logger hears the stop
    log.reset();
    ok += r.success ? 1 : 0;
    GAP_LOG_INFO("live episode %lld seed %lld: %s in %.2f s", static_cast<long long>(i),
                 static_cast<long long>(r.seed), r.success ? "success" : "FAILED", r.duration_s);
    s.episodes.push_back(r);
  }
  s.success_rate = s.episodes.empty() ? 0.0 : static_cast<double>(ok) / static_cast<double>(s.episodes.size());
  s.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::ofstream out(std::filesystem::path(cfg.out_dir) / "summary.json");
  out << summary_json(s) << "\n";
  return s;
}

std::string summary_json(const CollectSummary& s) {
  nlohmann::json j;
  j["episodes"] = nlohmann::json::array();
  for (const auto& e : s.episodes) {
    j["episodes"].push_back({{"episode", e.episode}, {"task", e.task}, {"seed", e.seed},
                             {"placement", e.placement}, {"perturbation", e.perturbation},
                             {"success", e.success}, {"duration_s", e.duration_s}, {"steps", e.steps},
                             {"ticks", e.ticks}, {"log", e.log_file}});
  }
  j["num_episodes"] = s.episodes.size();
  j["success_rate"] = s.success_rate;
  j["wall_s"] = s.wall_s;
  return j.dump(2);
}

}  // namespace gap::sim_bridge
