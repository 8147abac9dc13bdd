#include "gap/sim_bridge/collect.hpp"

#include <gap/episode_t.hpp>
#include <gap/sim_control_t.hpp>
#include <gap/sim_task_t.hpp>
#include <nlohmann/json.hpp>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <thread>

#include "gap/common/app.hpp"
#include "gap/common/atomic_file.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/log.hpp"
#include "gap/sim_bridge/lockstep.hpp"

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


gap::EpisodeResult collection_plan(const CollectConfig& collect, int64_t index) {
  const auto placement = parse_placement(collect.placement);
  const auto perturbation = parse_perturbation(collect.perturbation);
  if (find_task(collect.task) == nullptr) throw gap::ConfigError("config", "collect.task", "unknown task");
  if (!placement) throw gap::ConfigError("config", "collect.placement", "must be id or ood");
  if (!perturbation) throw gap::ConfigError("config", "collect.perturbation", "unknown perturbation");
  gap::EpisodeResult plan;
  plan.policy = "expert";
  plan.task = collect.task;
  plan.placement = placement_name(*placement);
  plan.perturbation = perturbation_name(*perturbation);
  plan.episode = index;
  plan.placement_seed = collect.seed + index;
  return plan;
}

namespace {

std::string episode_log_name(int64_t index) {
  char name[64];
  std::snprintf(name, sizeof(name), "episode_%05lld.lcmlog", static_cast<long long>(index));
  return name;
}

/// Success rate and wall time of `s`, written to out_dir/summary.json.
void finish_summary(CollectSummary* s, const std::string& out_dir, std::chrono::steady_clock::time_point t0) {
  int64_t ok = 0;
  for (const auto& e : s->episodes) ok += e.success ? 1 : 0;
  s->success_rate = s->episodes.empty() ? 0.0 : static_cast<double>(ok) / static_cast<double>(s->episodes.size());
  s->wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  gap::write_file_atomic((std::filesystem::path(out_dir) / "summary.json").string(), summary_json(*s) + "\n");
}

}  // namespace

struct Collector::Impl {
  Impl(const gap::RobotModel& robot, const SimConfig& sim, const gap::controller::ServoConfig& servo,
       const ExpertConfig& expert_config, const CollectConfig& c, GlContextFactory gl)
      : cfg(c), runner(robot, sim, servo, std::move(gl)), expert(expert_actor(expert_config)) {}
  CollectConfig cfg;
  LockstepRunner runner;
  ActorFactory expert;
};

namespace {

SimConfig collection_sim(SimConfig sim, const CollectConfig& collect) {
  sim.task = collect.task;
  return sim;
}

ExpertConfig collection_expert(ExpertConfig expert, const CollectConfig& collect) {
  expert.dart_std = collect.dart_std >= 0 ? collect.dart_std : find_task(collect.task)->dart_std;
  return expert;
}

}  // namespace

Collector::Collector(const gap::RobotModel& robot, const SimConfig& sim, const gap::controller::ServoConfig& servo,
                     const ExpertConfig& expert, const CollectConfig& collect, GlContextFactory gl) {
  collection_plan(collect, 0);  // the configuration errors before anything starts
  impl_ = std::make_unique<Impl>(robot, collection_sim(sim, collect), servo, collection_expert(expert, collect),
                                 collect, std::move(gl));
  std::filesystem::create_directories(collect.out_dir);
}

Collector::~Collector() = default;

gap::EpisodeResult Collector::run_episode(int64_t index) {
  Impl& m = *impl_;
  EpisodeOptions options;
  options.settle_s = m.cfg.settle_s;
  if (m.cfg.write_logs) options.log_path = (std::filesystem::path(m.cfg.out_dir) / episode_log_name(index)).string();
  return m.runner.run(collection_plan(m.cfg, index), m.expert, options);
}

CollectSummary Collector::run() {
  Impl& m = *impl_;
  CollectSummary s;
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t i = 0; i < m.cfg.episodes; ++i) {
    s.episodes.push_back(run_episode(i));
    const auto& e = s.episodes.back();
    GAP_LOG_INFO("episode %lld seed %lld: %s in %.2f s (%lld steps)", static_cast<long long>(i),
                 static_cast<long long>(e.placement_seed), e.success ? "success" : "FAILED", e.duration_s,
                 static_cast<long long>(e.steps));
  }
  finish_summary(&s, m.cfg.out_dir, t0);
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

gap::EpisodeResult LiveEpisodes::run(const gap::EpisodeResult& plan, const Options& o,
                                     const std::function<int64_t()>& steps, const std::function<void()>& poll) {
  Impl& m = *impl_;
  gap::EpisodeResult r = plan;
  reset_request(plan, "live episode");  // the same checks as a lockstep episode
  const double limit = o.time_limit_s > 0 ? o.time_limit_s : find_task(plan.task)->time_limit_s;
  using Clock = std::chrono::steady_clock;
  auto poll_for = [&](int ms) {
    m.node.handle_for(ms);
    if (poll) poll();
  };
  gap::sim_control_t c{};
  c.command = gap::sim_control_t::COMMAND_RESET;
  c.task = r.task;
  c.seed = r.placement_seed;
  c.placement = r.placement;
  c.perturbation = r.perturbation;
  m.control.publish(&c);
  // Wait for the new episode's first SIM_TASK.
  const auto reset_deadline = Clock::now() + std::chrono::duration<double>(o.reset_timeout_s);
  const gap::sim_task_t* t = nullptr;
  while (true) {
    poll_for(50);
    t = m.task_sub.latest();
    if (t != nullptr && t->task == r.task && t->seed == r.placement_seed && t->elapsed_s < 0.5) break;
    if (Clock::now() > reset_deadline) throw std::runtime_error("gap-sim did not answer SIM_CONTROL reset");
  }
  const int64_t start_us = t->utime;
  auto event = gap::episode_event(r, gap::episode_t::EVENT_START, start_us);
  m.episodes.publish(&event);
  int64_t end_us = start_us;
  auto heard = Clock::now();
  while (!gap::stop_requested()) {
    poll_for(50);
    if (m.task_sub.take() != nullptr) heard = Clock::now();
    if (std::chrono::duration<double>(Clock::now() - heard).count() > o.silence_timeout_s)
      throw std::runtime_error("gap-sim fell silent (no SIM_TASK for " + std::to_string(o.silence_timeout_s) + " s)");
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
  event = gap::episode_event(r, gap::episode_t::EVENT_STOP, end_us);
  m.episodes.publish(&event);
  return r;
}

CollectSummary run_live_collection(const CollectConfig& cfg, const std::string& lcm_url, const std::string& logger) {
  collection_plan(cfg, 0);  // the configuration errors before anything starts
  gap::LcmNode node(lcm_url);
  LiveEpisodes live(node);
  std::filesystem::create_directories(cfg.out_dir);
  CollectSummary s;
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t i = 0; i < cfg.episodes && !gap::stop_requested(); ++i) {
    // The log under a temporary name until its episode is complete (declared first: the
    // logger stops before a failed episode's temporary is removed).
    std::optional<gap::StagedPath> staged;
    std::unique_ptr<LoggerProcess> log;
    std::string log_file;
    if (!logger.empty() && cfg.write_logs) {
      log_file = episode_log_name(i);
      staged.emplace((std::filesystem::path(cfg.out_dir) / log_file).string());
      log = std::make_unique<LoggerProcess>(logger, lcm_url, staged->temp());
      std::this_thread::sleep_for(std::chrono::milliseconds(500));  // let it subscribe
    }
    gap::EpisodeResult r = live.run(collection_plan(cfg, i), LiveEpisodes::Options{});
    r.log_file = log_file;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the logger hears the stop
    log.reset();
    if (gap::stop_requested()) break;  // an interrupted episode is neither logged nor counted
    if (staged) staged->commit();
    GAP_LOG_INFO("live episode %lld seed %lld: %s in %.2f s", static_cast<long long>(i),
                 static_cast<long long>(r.placement_seed), r.success ? "success" : "FAILED", r.duration_s);
    s.episodes.push_back(r);
  }
  // Interrupted (SIGINT / SIGTERM): the finished episodes' logs stay, but no summary.json
  // that would look like the whole collection.
  if (gap::stop_requested())
    throw std::runtime_error("interrupted after " + std::to_string(s.episodes.size()) + " of " +
                             std::to_string(cfg.episodes) + " episodes; no summary.json written to " + cfg.out_dir);
  finish_summary(&s, cfg.out_dir, t0);
  return s;
}

std::string summary_json(const CollectSummary& s) {
  nlohmann::json j;
  j["episodes"] = nlohmann::json::array();
  for (const auto& e : s.episodes) {
    j["episodes"].push_back({{"episode", e.episode}, {"task", e.task}, {"seed", e.placement_seed},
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
