#include "gap/sim_bridge/lockstep.hpp"

#include <gap/episode_t.hpp>

#include <filesystem>
#include <optional>

#include "gap/common/atomic_file.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/config.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/bus_log.hpp"
#include "gap/sim_bridge/tasks.hpp"

namespace gap::sim_bridge {

namespace {

class ExpertActor final : public Actor {
 public:
  ExpertActor(gap::LcmNode& node, const ExpertConfig& config) : expert_(node, config) {}
  int64_t chunks() const override { return expert_.chunks_this_episode(); }

 private:
  ExpertNode expert_;
};

}  // namespace

ActorFactory expert_actor(const ExpertConfig& config) {
  return [config](gap::LcmNode& node) -> std::unique_ptr<Actor> { return std::make_unique<ExpertActor>(node, config); };
}

ResetRequest reset_request(const gap::EpisodeResult& plan, const std::string& source) {
  const auto placement = parse_placement(plan.placement);
  const auto perturbation = parse_perturbation(plan.perturbation);
  if (find_task(plan.task) == nullptr) throw gap::ConfigError(source, "task", "unknown task '" + plan.task + "'");
  if (!placement) throw gap::ConfigError(source, "placement", "must be id or ood");
  if (!perturbation) throw gap::ConfigError(source, "perturbation", "unknown perturbation '" + plan.perturbation + "'");
  ResetRequest req;
  req.task = plan.task;
  req.seed = static_cast<uint64_t>(plan.placement_seed);
  req.placement = *placement;
  req.perturbation = *perturbation;
  return req;
}

struct LockstepRunner::Impl {
  Impl(const gap::RobotModel& r, const SimConfig& s, const gap::controller::ServoConfig& v)
      : robot(r), sim_cfg(s), servo_cfg(v) {
    sim_cfg.clock = "lockstep";
  }
  gap::RobotModel robot;
  SimConfig sim_cfg;
  gap::controller::ServoConfig servo_cfg;
  gap::LcmNode node{"memq://"};
  std::unique_ptr<SimNode> sim;
  gap::Publisher<gap::episode_t> episode_pub{node, gap::channels::kEpisode};
  std::unique_ptr<BusLogWriter> log;  // made with the first logged episode
};

LockstepRunner::LockstepRunner(const gap::RobotModel& robot, const SimConfig& sim,
                               const gap::controller::ServoConfig& servo, GlContextFactory gl)
    : impl_(std::make_unique<Impl>(robot, sim, servo)) {
  impl_->sim = std::make_unique<SimNode>(impl_->node, impl_->robot, impl_->sim_cfg, std::move(gl));
}

LockstepRunner::~LockstepRunner() = default;

gap::EpisodeResult LockstepRunner::run(const gap::EpisodeResult& plan, const ActorFactory& make_actor,
                                       const EpisodeOptions& options) {
  Impl& m = *impl_;
  gap::EpisodeResult r = plan;
  m.sim->reset(reset_request(plan, "lockstep episode"));
  m.node.handle_pending();  // drop anything left from the previous episode
  SimWorld& world = m.sim->world();
  const bool logged = !options.log_path.empty();
  // The log is written under a temporary name and renamed once the episode is complete: an
  // episode that throws (or a killed run) leaves no log at the final name.
  std::optional<gap::StagedPath> staged;
  if (logged) {
    if (!m.log) m.log = std::make_unique<BusLogWriter>(m.node);
    staged.emplace(options.log_path);
    m.log->open(staged->temp());
    m.log->set_time(world.time_us());
    r.log_file = std::filesystem::path(options.log_path).filename().string();
  }
  // Fresh servo and actor per episode: nothing leaks from one episode into the next.
  auto servo = std::make_unique<gap::controller::ServoNode>(m.node, m.robot, m.servo_cfg);
  auto actor = make_actor(m.node);
  const int64_t start_us = world.time_us();
  auto event = gap::episode_event(r, gap::episode_t::EVENT_START, start_us);
  m.episode_pub.publish(&event);
  m.node.handle_pending();

  const double limit = options.time_limit_s > 0 ? options.time_limit_s : world.task().time_limit_s;
  int64_t success_us = -1;
  while (true) {
    if (logged) m.log->set_time(world.time_us());
    m.sim->lockstep_tick();
    actor->after_tick();
    ++r.ticks;
    if (success_us < 0 && world.success()) success_us = world.time_us();
    if (success_us >= 0 && static_cast<double>(world.time_us() - success_us) * 1e-6 >= options.settle_s) break;
    if (world.elapsed_s() >= limit) break;
  }
  r.success = success_us >= 0;
  r.duration_s = static_cast<double>((r.success ? success_us : world.time_us()) - start_us) * 1e-6;
  r.steps = actor->chunks();
  event = gap::episode_event(r, gap::episode_t::EVENT_STOP, world.time_us());
  if (logged) m.log->set_time(world.time_us());
  m.episode_pub.publish(&event);
  m.node.handle_pending();
  if (logged) {
    m.log->close();
    staged->commit();
  }
  actor.reset();
  servo.reset();
  return r;
}

}  // namespace gap::sim_bridge
