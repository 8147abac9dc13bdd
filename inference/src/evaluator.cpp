#include "gap/inference/evaluator.hpp"

#include <gap/action_chunk_t.hpp>
#include <gap/episode_t.hpp>

#include <cstdio>
#include <filesystem>

#include "gap/common/channels.hpp"
#include "gap/common/config.hpp"
#include "gap/controller/servo_node.hpp"
#include "gap/sim_bridge/bus_log.hpp"
#include "gap/sim_bridge/expert.hpp"
#include "gap/sim_bridge/tasks.hpp"

namespace gap::inference {

namespace {

class ExpertActor final : public Actor {
 public:
  explicit ExpertActor(gap::LcmNode& node) : expert_(node, gap::sim_bridge::ExpertConfig{}) {}
  int64_t chunks() const override { return expert_.chunks_this_episode(); }

 private:
  gap::sim_bridge::ExpertNode expert_;
};

/// Lets every rollout's InferNode use one loaded model (forwards all of PolicyBackend).
class BorrowedPolicy final : public PolicyBackend {
 public:
  explicit BorrowedPolicy(PolicyBackend* p) : p_(p) {}
  std::string model_id() const override { return p_->model_id(); }
  std::string device() const override { return p_->device(); }
  int history() const override { return p_->history(); }
  int horizon() const override { return p_->horizon(); }
  double dt() const override { return p_->dt(); }
  std::vector<CameraInput> cameras() const override { return p_->cameras(); }
  bool act(const std::vector<const Observation*>& h, std::vector<ChunkStep>* out) override { return p_->act(h, out); }
  void set_frame_cache(bool on) override { p_->set_frame_cache(on); }
  BackendStats stats() const override { return p_->stats(); }

 private:
  PolicyBackend* p_;
};

/// The same for the phase estimator (forwards all of PhaseEstimator, lag() included).
class BorrowedPhase final : public PhaseEstimator {
 public:
  explicit BorrowedPhase(PhaseEstimator* p) : p_(p) {}
  std::string model_id() const override { return p_->model_id(); }
  double update(const gap::trainer::State7& s) override { return p_->update(s); }
  int lag() const override { return p_->lag(); }  // PHASE stamps rho with the tick it belongs to
  void reset() override { p_->reset(); }

 private:
  PhaseEstimator* p_;
};

class PolicyActor final : public Actor {
 public:
  PolicyActor(gap::LcmNode& node, PolicyBackend* policy, PhaseEstimator* phase, const InferConfig& config)
      : infer_(node, std::make_unique<BorrowedPolicy>(policy),
               phase != nullptr ? std::make_unique<BorrowedPhase>(phase) : nullptr, config) {
    infer_.reset();  // the phase estimator is shared: start it afresh
  }
  void after_tick() override { infer_.poll(0); }
  int64_t chunks() const override { return infer_.status().published; }

 private:
  InferNode infer_;
};

/// Two policies on private channels and a relay that forwards one of them to POLICY_ACTION.
class InterventionActor final : public Actor {
 public:
  InterventionActor(gap::LcmNode& node, PolicyBackend* base, PhaseEstimator* base_phase, PolicyBackend* other,
                    PhaseEstimator* other_phase, InferConfig config, int start, int length)
      : base_(node, base, base_phase, with_channel(config, "POLICY_ACTION_BASE")),
        other_(node, other, other_phase, with_channel(config, "POLICY_ACTION_SWITCH")),
        base_sub_(node, "POLICY_ACTION_BASE"),
        other_sub_(node, "POLICY_ACTION_SWITCH"),
        pub_(node, gap::channels::kPolicyAction),
        start_(start),
        end_(start + length) {
    base_sub_.on_message([this](const gap::action_chunk_t& c) {
      const bool in_window = index_ >= start_ && index_ < end_;
      ++index_;
      if (in_window) {
        switch_utime_ = c.obs_utime;  // the other policy's chunk for this observation goes out
        return;
      }
      forward(c);
    });
    other_sub_.on_message([this](const gap::action_chunk_t& c) {
      if (c.obs_utime == switch_utime_) forward(c);
    });
  }
  void after_tick() override {
    base_.after_tick();
    other_.after_tick();
  }
  int64_t chunks() const override { return forwarded_; }

 private:
  static InferConfig with_channel(InferConfig c, const char* channel) {
    c.action_channel = channel;
    return c;
  }
  void forward(const gap::action_chunk_t& c) {
    out_ = c;
    out_.session = 0x1a7e5;  // one session for the servo, whichever policy computed the chunk
    pub_.publish(&out_);
    ++forwarded_;
  }
  PolicyActor base_;
  PolicyActor other_;
  gap::LatestSubscription<gap::action_chunk_t> base_sub_;
  gap::LatestSubscription<gap::action_chunk_t> other_sub_;
  gap::Publisher<gap::action_chunk_t> pub_;
  gap::action_chunk_t out_{};
  int start_;
  int end_;
  int index_ = 0;
  int64_t switch_utime_ = INT64_MIN;
  int64_t forwarded_ = 0;
};

}  // namespace

ActorFactory intervention_actor(PolicyBackend* base, PhaseEstimator* base_phase, PolicyBackend* other,
                                PhaseEstimator* other_phase, InferConfig config, int window_start,
                                int window_length) {
  config.synchronous = true;
  config.warmup_runs = 0;
  return [=](gap::LcmNode& node) -> std::unique_ptr<Actor> {
    return std::make_unique<InterventionActor>(node, base, base_phase, other, other_phase, config, window_start,
                                               window_length);
  };
}

ActorFactory expert_actor() {
  return [](gap::LcmNode& node) -> std::unique_ptr<Actor> { return std::make_unique<ExpertActor>(node); };
}

ActorFactory policy_actor(PolicyBackend* policy, PhaseEstimator* phase, InferConfig config) {
  config.synchronous = true;  // lockstep: the policy runs inside the tick
  config.warmup_runs = 0;     // warmed up once by whoever loaded it
  return [policy, phase, config](gap::LcmNode& node) -> std::unique_ptr<Actor> {
    return std::make_unique<PolicyActor>(node, policy, phase, config);
  };
}

struct Evaluator::Impl {
  gap::RobotModel robot;
  gap::sim_bridge::SimConfig sim_cfg;
  gap::controller::ServoConfig servo_cfg;
  gap::LcmNode node{"memq://"};
  std::unique_ptr<gap::sim_bridge::SimNode> sim;
  gap::Publisher<gap::episode_t> episode_pub{node, gap::channels::kEpisode};
  std::unique_ptr<gap::sim_bridge::BusLogWriter> log;  // with EvalPlan::record_dir
};

Evaluator::Evaluator(const gap::RobotModel& robot, const gap::sim_bridge::SimConfig& sim,
                     const gap::controller::ServoConfig& servo, gap::sim_bridge::GlContextFactory gl)
    : impl_(std::make_unique<Impl>()) {
  impl_->robot = robot;
  impl_->sim_cfg = sim;
  impl_->sim_cfg.clock = "lockstep";
  impl_->servo_cfg = servo;
  impl_->sim = std::make_unique<gap::sim_bridge::SimNode>(impl_->node, impl_->robot, impl_->sim_cfg, std::move(gl));
}

Evaluator::~Evaluator() = default;

RolloutResult planned_rollout(const EvalPlan& plan, const std::string& label, int seed, int episode) {
  RolloutResult r;
  r.policy = label;
  r.task = plan.task;
  r.placement = plan.placement;
  r.perturbation = plan.perturbation;
  r.seed = seed;
  r.episode = episode;
  r.placement_seed = plan.seed_base + 1000 * static_cast<int64_t>(seed) + episode;
  return r;
}

std::vector<RolloutResult> Evaluator::run(const std::string& label, const ActorFactory& make_actor,
                                          const EvalPlan& plan,
                                          const std::function<void(const RolloutResult&)>& on_rollout) {
  Impl& m = *impl_;
  const auto placement = gap::sim_bridge::parse_placement(plan.placement);
  const auto perturbation = gap::sim_bridge::parse_perturbation(plan.perturbation);
  if (gap::sim_bridge::find_task(plan.task) == nullptr) throw gap::ConfigError("gap-eval", "task", "unknown task '" + plan.task + "'");
  if (!placement) throw gap::ConfigError("gap-eval", "placement", "must be id or ood");
  if (!perturbation) throw gap::ConfigError("gap-eval", "perturbation", "unknown perturbation '" + plan.perturbation + "'");
  std::vector<RolloutResult> results;
  if (!plan.record_dir.empty()) {
    std::filesystem::create_directories(plan.record_dir);
    if (!m.log) m.log = std::make_unique<gap::sim_bridge::BusLogWriter>(m.node);
  }
  for (int s = 0; s < plan.seeds; ++s) {
    for (int e = 0; e < plan.episodes; ++e) {
      RolloutResult r = planned_rollout(plan, label, s, e);
      gap::sim_bridge::ResetRequest req;
      req.task = plan.task;
      req.seed = static_cast<uint64_t>(r.placement_seed);
      req.placement = *placement;
      req.perturbation = *perturbation;
      m.sim->reset(req);
      m.node.handle_pending();  // drop anything left from the previous rollout
      const bool record = m.log && !plan.record_dir.empty();
      if (record) {
        char name[256];
        std::snprintf(name, sizeof(name), "%s_%s_s%d_e%d.lcmlog", label.c_str(), plan.placement.c_str(), s, e);
        m.log->open((std::filesystem::path(plan.record_dir) / name).string());
        m.log->set_time(m.sim->world().time_us());
      }
      // Fresh servo and actor per rollout: nothing leaks from one rollout into the next.
      auto servo = std::make_unique<gap::controller::ServoNode>(m.node, m.robot, m.servo_cfg);
      auto actor = make_actor(m.node);
      gap::sim_bridge::SimWorld& world = m.sim->world();
      gap::episode_t ev{};
      ev.utime = world.time_us();
      ev.event = gap::episode_t::EVENT_START;
      ev.episode = e;
      ev.task = plan.task;
      ev.seed = r.placement_seed;
      ev.placement = plan.placement;
      ev.perturbation = plan.perturbation;
      m.episode_pub.publish(&ev);
      m.node.handle_pending();
      const double limit = plan.time_limit_s > 0 ? plan.time_limit_s : world.task().time_limit_s;
      const int64_t start_us = world.time_us();
      while (true) {
        if (record) m.log->set_time(world.time_us());
        m.sim->lockstep_tick();
        actor->after_tick();
        if (world.success()) {
          r.success = true;
          break;
        }
        if (world.elapsed_s() >= limit) break;
      }
      r.duration_s = static_cast<double>(world.time_us() - start_us) * 1e-6;
      r.steps = actor->chunks();
      ev.utime = world.time_us();
      ev.event = gap::episode_t::EVENT_STOP;
      ev.success = r.success;
      ev.duration_s = r.duration_s;
      ev.steps = static_cast<int32_t>(r.steps);
      m.episode_pub.publish(&ev);
      if (record) m.log->set_time(world.time_us());
      m.node.handle_pending();
      if (record) m.log->close();
      actor.reset();
      servo.reset();
      results.push_back(r);
      if (on_rollout) on_rollout(r);
    }
  }
  return results;
}

}  // namespace gap::inference
