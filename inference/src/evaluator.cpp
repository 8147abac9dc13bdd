#include "gap/inference/evaluator.hpp"

#include <gap/action_chunk_t.hpp>

#include <cstdio>
#include <filesystem>

#include "gap/common/channels.hpp"
#include "gap/common/config.hpp"
#include "gap/sim_bridge/expert.hpp"

namespace gap::inference {

namespace {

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

ActorFactory expert_actor() { return gap::sim_bridge::expert_actor(gap::sim_bridge::ExpertConfig{}); }

ActorFactory policy_actor(PolicyBackend* policy, PhaseEstimator* phase, InferConfig config) {
  config.synchronous = true;  // lockstep: the policy runs inside the tick
  config.warmup_runs = 0;     // warmed up once by whoever loaded it
  return [policy, phase, config](gap::LcmNode& node) -> std::unique_ptr<Actor> {
    return std::make_unique<PolicyActor>(node, policy, phase, config);
  };
}

struct Evaluator::Impl {
  Impl(const gap::RobotModel& robot, const gap::sim_bridge::SimConfig& sim, const gap::controller::ServoConfig& servo,
       gap::sim_bridge::GlContextFactory gl)
      : runner(robot, sim, servo, std::move(gl)) {}
  gap::sim_bridge::LockstepRunner runner;
};

Evaluator::Evaluator(const gap::RobotModel& robot, const gap::sim_bridge::SimConfig& sim,
                     const gap::controller::ServoConfig& servo, gap::sim_bridge::GlContextFactory gl)
    : impl_(std::make_unique<Impl>(robot, sim, servo, std::move(gl))) {}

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
  gap::sim_bridge::reset_request(planned_rollout(plan, label, 0, 0), "gap-eval");  // a bad plan runs nothing
  if (!plan.record_dir.empty()) std::filesystem::create_directories(plan.record_dir);
  gap::sim_bridge::EpisodeOptions options;
  options.time_limit_s = plan.time_limit_s;
  std::vector<RolloutResult> results;
  for (int s = 0; s < plan.seeds; ++s) {
    for (int e = 0; e < plan.episodes; ++e) {
      if (!plan.record_dir.empty()) {
        char name[256];
        std::snprintf(name, sizeof(name), "%s_%s_s%d_e%d.lcmlog", label.c_str(), plan.placement.c_str(), s, e);
        options.log_path = (std::filesystem::path(plan.record_dir) / name).string();
      }
      results.push_back(impl_->runner.run(planned_rollout(plan, label, s, e), make_actor, options));
      if (on_rollout) on_rollout(results.back());
    }
  }
  return results;
}

}  // namespace gap::inference
