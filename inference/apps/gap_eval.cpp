// gap-eval: paper-style evaluation in lockstep (docs/inference.md).
#include <filesystem>
#include <sstream>

#include <nlohmann/json.hpp>

#include "gap/common/app.hpp"
#include "gap/common/atomic_file.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/common/plot.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/eval_report.hpp"
#include "gap/inference/evaluator.hpp"
#include "gap/inference/live_eval.hpp"
#include "gap/inference/probe.hpp"
#include "gap/inference/reliance.hpp"

namespace fs = std::filesystem;
using namespace gap::inference;

namespace {

struct LoadedPolicy {
  std::string label;
  CheckpointBackends backends;  // empty for the expert
};

std::vector<std::string> split(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

LoadedPolicy load_policy(const std::string& spec, const InferConfig& cfg) {
  LoadedPolicy p;
  if (spec == "expert") {
    p.label = "expert";
    return p;
  }
  p.backends = load_checkpoint(spec, cfg.device, cfg.threads);
  p.label = fs::path(spec).stem().string();
  // Warm up once (the per-rollout nodes skip it).
  InferConfig warm = cfg;
  std::vector<Observation> dummy(static_cast<size_t>(p.backends.policy->history()));
  std::vector<const Observation*> ptrs;
  for (auto& o : dummy) {
    for (const auto& c : p.backends.policy->cameras())
      o.images.emplace_back(static_cast<size_t>(c.width) * c.height * 3, 128);
    ptrs.push_back(&o);
  }
  std::vector<ChunkStep> out;
  for (int i = 0; i < cfg.warmup_runs; ++i) p.backends.policy->act(ptrs, &out);
  return p;
}

ActorFactory factory_for(const LoadedPolicy& p, const InferConfig& cfg) {
  if (!p.backends.policy) return expert_actor();
  return policy_actor(p.backends.policy.get(), p.backends.phase.get(), cfg);
}

void print_progress(const RolloutResult& r, int done, int total, double wall_s) {
  std::fprintf(stderr, "\r[%d/%d] %s %s seed %lld ep %lld: %s in %.1f s sim (%.1f s wall)   ", done, total,
               r.policy.c_str(), r.task.c_str(), static_cast<long long>(r.seed), static_cast<long long>(r.episode),
               r.success ? "success" : "failure", r.duration_s, wall_s);
  if (done == total) std::fprintf(stderr, "\n");
}

/// Success vs window start as a PNG line plot.
void plot_intervention(const std::string& path, const std::vector<int>& starts, const std::vector<double>& success,
                       double base_success, const std::string& title) {
  gap::plot::Panel p;
  p.title = title;
  p.x_label = "window start (policy step)";
  p.y_label = "success %";
  p.x_min = 0;
  p.x_max = starts.empty() ? 1 : std::max(1, starts.back());
  p.y_min = 0;
  p.y_max = 100;
  p.y_ticks = {0, 25, 50, 75, 100};
  p.x_ticks.assign(starts.begin(), starts.end());  // labels that would collide are left out
  p.hlines.push_back({base_success, {200, 0, 0}, 1, false, "base alone"});  // every field: -Wextra
  gap::plot::Series s;
  s.name = "switched for the window";
  s.color = {0, 80, 200};
  s.x.assign(starts.begin(), starts.end());
  s.y = success;
  s.markers = true;
  p.series = {s};
  gap::plot::Figure fig(760, 400);
  fig.draw(p, {0, 0, 760, 400});
  fig.save_png(path);
}

/// `gap-eval reliance`: its options, and running it (the work is in reliance.hpp).
struct RelianceCommand {
  CLI::App* cmd = nullptr;
  RelianceOptions opt;
  std::vector<std::string> pairs;  // "A:B"
  std::string out = "reliance";
};

void add_reliance_command(CLI::App& app, RelianceCommand& r) {
  r.cmd = app.add_subcommand(
      "reliance",
      "Modality reliance of a policy, offline on a dataset: for episode pairs (A, B), A's states with B's camera "
      "frames (does the chunk follow the image or the state?), and A's frames with perturbed states (theta set to "
      "tool-down; 1 cm position noise: how far does it move?), per phase. Writes DIR/reliance.json, DIR/reliance.md "
      "and prints one line");
  CLI::App* c = r.cmd;
  c->add_option("--policy", r.opt.policy, "Checkpoint (gap-train policy)")->required()->check(CLI::ExistingFile);
  c->add_option("--data", r.opt.data, "Dataset with the policy's cameras and horizon")->required();
  c->add_option("--pairs", r.opt.pairs, "Ordered episode pairs (from the val split; all episodes if it has < 2)")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  c->add_option("--pair", r.pairs, "Explicit pair A:B of episode indices (repeatable; replaces --pairs; A:A allowed)");
  c->add_option("--max-samples", r.opt.max_samples, "At most this many (pair, t) samples, drawn with --seed; 0: all")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40))
      ->capture_default_str();
  c->add_option("--seed", r.opt.seed, "Seed of the pairs, the subsample and the position noise")->capture_default_str();
  c->add_option("--noise", r.opt.noise_m, "position_noise: std per axis [m]")->check(CLI::Range(0.0, 1.0))->capture_default_str();
  c->add_option("--threads", r.opt.threads, "Torch threads")->check(CLI::Range(1, 256))->capture_default_str();
  c->add_option("--device", r.opt.device, "cpu | cuda")->capture_default_str();
  c->add_option("--out", r.out, "Output directory")->capture_default_str();
  c->fallthrough();  // --log-level etc. after the subcommand too
}

int run_reliance_command(RelianceCommand& r, const gap::StandardOptions& options) {
  gap::ConfigSchema none;  // no configuration keys; this applies --log-level
  if (!gap::apply_standard_options(options, none)) return 0;
  gap::require_directory("--data", r.opt.data, "manifest.json");
  for (const auto& p : r.pairs) {
    const size_t colon = p.find(':');
    try {
      size_t n1 = 0, n2 = 0;
      const int a = std::stoi(p.substr(0, colon), &n1), b = std::stoi(p.substr(colon + 1), &n2);
      if (colon == std::string::npos || n1 != colon || n2 != p.size() - colon - 1) throw std::invalid_argument(p);
      r.opt.explicit_pairs.emplace_back(a, b);
    } catch (const std::exception&) {
      throw gap::ConfigError("--pair", "pair", "'" + p + "' is not A:B (two episode indices)");
    }
  }
  const RelianceResult res = run_reliance(r.opt, [](const char* line) { GAP_LOG_INFO("%s", line); });
  write_reliance(res, r.out);
  std::printf("%s\n", reliance_summary(res, r.out).c_str());
  return 0;
}

/// `gap-eval probe`.
struct ProbeCommand {
  CLI::App* cmd = nullptr;
  ProbeOptions opt;
  std::string out = "probe";
  bool no_proprio = false;
};

void add_probe_command(CLI::App& app, ProbeCommand& p) {
  p.cmd = app.add_subcommand(
      "probe",
      "Linear probing of the frozen visual branch (the paper's appendix): extract the policy's vision-chunk output z_v "
      "for every dataset sample, train a head on z_v alone to predict the normalised action chunk on the train split, "
      "report its MSE on the val split next to the same probe on z_s, a predict-the-mean baseline and the policy "
      "itself. Writes DIR/probe.json and prints a table");
  CLI::App* c = p.cmd;
  ProbeOptions& o = p.opt;
  c->add_option("--policy", o.policy, "Checkpoint (gap-train policy)")->required()->check(CLI::ExistingFile);
  c->add_option("--data", o.data, "Dataset (normally the policy's own: train split trains, val split evaluates)")
      ->required();
  c->add_option("--epochs", o.epochs, "Probe training epochs")->check(CLI::Range(1, 100000))->capture_default_str();
  c->add_option("--head", o.head, "linear | mlp (the policy head's shape)")
      ->check(CLI::IsMember({"linear", "mlp"}))
      ->capture_default_str();
  c->add_option("--batch", o.batch, "Probe batch")->check(CLI::Range(1, 1000000))->capture_default_str();
  c->add_option("--lr", o.lr, "Adam learning rate")->check(CLI::Range(1e-8, 10.0))->capture_default_str();
  c->add_option("--weight-decay", o.weight_decay, "Adam weight decay")->check(CLI::Range(0.0, 10.0))->capture_default_str();
  c->add_option("--seed", o.seed, "Seed of the probe's initialisation and shuffling")->capture_default_str();
  c->add_option("--threads", o.threads, "Torch threads")->check(CLI::Range(1, 256))->capture_default_str();
  c->add_option("--device", o.device, "Device of the frozen policy (cpu | cuda)")->capture_default_str();
  c->add_flag("--no-proprio", p.no_proprio, "Do not probe the proprioception features");
  c->add_option("--eval-data", o.eval_data,
                "A second dataset (e.g. collected with --placement ood) to evaluate the trained probes on, all samples");
  c->add_option("--out", p.out, "Output directory")->capture_default_str();
  c->fallthrough();  // --log-level etc. after the subcommand too
}

int run_probe_command(ProbeCommand& p, const gap::StandardOptions& options) {
  p.opt.proprio = !p.no_proprio;
  gap::ConfigSchema none;  // the probe has no configuration keys; this applies --log-level
  if (!gap::apply_standard_options(options, none)) return 0;
  gap::require_directory("--data", p.opt.data, "manifest.json");
  if (!p.opt.eval_data.empty()) gap::require_directory("--eval-data", p.opt.eval_data, "manifest.json");
  const ProbeResult r = run_probe(p.opt, [](const char* line) { GAP_LOG_INFO("%s", line); });
  fs::create_directories(p.out);
  const std::string path = p.out + "/probe.json";
  gap::write_file_atomic(path, probe_json(r) + "\n");
  const bool frozen = r.weights_digest_before == r.weights_digest_after;
  std::printf("%s\n%s probe of %s on %s (%lld train / %lld val samples); weights %s; wrote %s\n", probe_table(r).c_str(),
              p.opt.head.c_str(), p.opt.policy.c_str(), p.opt.data.c_str(), static_cast<long long>(r.train_samples),
              static_cast<long long>(r.val_samples), frozen ? "unchanged (frozen)" : "CHANGED", path.c_str());
  return frozen ? 0 : 1;
}

/// The top-level evaluation (lockstep or --live) and its options: the flags fill `plan`.
struct EvalCommand {
  gap::StandardOptions options;
  EvalPlan plan;
  std::string policies, out = "eval";
  bool live = false;
  LiveOptions live_opt;

  std::string table_title(const char* suffix) const {
    return plan.task + " (" + plan.placement + (plan.perturbation.empty() ? "" : ", " + plan.perturbation) + suffix + ")";
  }
};

void add_eval_options(CLI::App& app, EvalCommand& e) {
  gap::add_standard_options(app, e.options);
  app.add_option("--policy", e.policies, "Checkpoints, comma-separated; 'expert' for the scripted expert");
  app.add_option("--task", e.plan.task, "Task")->capture_default_str();
  app.add_option("--episodes", e.plan.episodes, "Rollouts per seed")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--seeds", e.plan.seeds, "Evaluation seeds")->check(CLI::Range(1, 1000))->capture_default_str();
  app.add_option("--seed-base", e.plan.seed_base, "First placement seed")->capture_default_str();
  app.add_option("--placement", e.plan.placement, "id | ood")->check(CLI::IsMember({"id", "ood"}))->capture_default_str();
  app.add_option("--perturb", e.plan.perturbation, "table-color | object-color | lighting")
      ->check(CLI::IsMember({"", "table-color", "object-color", "lighting"}));
  app.add_option("--out", e.out, "Output directory")->capture_default_str();
  app.add_option("--record", e.plan.record_dir,
                 "Lockstep: write one LCM log per rollout into this directory (every message, sim time; "
                 "gap-train dataset --all reads them back)");
  app.add_option("--time-limit", e.plan.time_limit_s, "Rollout time limit [s of sim time]; 0: the task's own")
      ->check(CLI::Range(0.0, 3600.0))
      ->capture_default_str();
  app.add_flag("--live", e.live,
               "Run the real processes (gap-sim in real time, gap-servo, gap-infer or gap-expert) under gap-launch on a "
               "private udpm:// URL (--lcm-url to choose one) and drive the episodes over SIM_CONTROL / EPISODE; "
               "not deterministic. --set keys are passed to the process they belong to");
  app.add_option("--config-dir", e.live_opt.config_dir, "--live: directory of sim.toml, servo.toml, infer.toml, expert.toml")
      ->capture_default_str();
  app.add_option("--ready-timeout", e.live_opt.ready_timeout_s, "--live: seconds for the stack to come up")
      ->check(CLI::Range(1.0, 3600.0))
      ->capture_default_str();
}

/// `gap-eval intervention`.
struct InterventionCommand {
  CLI::App* cmd = nullptr;
  std::string base, other;
  int window = 10, stride = 10, max_start = 80;
};

void add_intervention_command(CLI::App& app, InterventionCommand& c) {
  c.cmd = app.add_subcommand("intervention",
                             "The paper's intervention experiment: run --base; replace its actions by --switch's "
                             "for one --window-step window; success vs window position, with a PNG plot");
  CLI::App* s = c.cmd;
  s->add_option("--base", c.base, "Base policy checkpoint (e.g. vision-only)")->required()->check(CLI::ExistingFile);
  s->add_option("--switch", c.other, "Policy whose actions replace the base's in the window")->required()->check(CLI::ExistingFile);
  s->add_option("--window", c.window, "Window length [policy steps]")->check(CLI::Range(1, 1000))->capture_default_str();
  s->add_option("--stride", c.stride, "Distance between window starts")->check(CLI::Range(1, 1000))->capture_default_str();
  s->add_option("--max-start", c.max_start, "Last window start")->check(CLI::Range(0, 100000))->capture_default_str();
}

// Progress on stderr, counted over a run of `total` rollouts.
struct Progress {
  int total = 0, done = 0;
  int64_t t0 = gap::monotonic_us();
  void operator()(const RolloutResult& r) { print_progress(r, ++done, total, seconds()); }
  double seconds() const { return static_cast<double>(gap::monotonic_us() - t0) * 1e-6; }
};

// The outputs appear whole or not at all (atomic_file.hpp): results.json, which readers such as
// gap-study take as the run's result, last.
void write_table(const EvalCommand& e, const std::vector<RolloutResult>& all, const std::string& table) {
  fs::create_directories(e.out);
  gap::StagedPath json(e.out + "/results.json");
  write_results_json(json.temp(), all);
  gap::write_file_atomic(e.out + "/results.md", table);
  json.commit();
}

int run_live_eval(EvalCommand& e) {
  if (!e.plan.record_dir.empty()) throw gap::ConfigError("--live", "record", "--record is for lockstep runs (record a live stack with gap-record)");
  if (gap::sim_bridge::find_task(e.plan.task) == nullptr) throw gap::ConfigError("--task", "task", "unknown task '" + e.plan.task + "'");
  gap::install_stop_signal_handlers();
  e.live_opt.work_dir = e.out + "/live";
  e.live_opt.lcm_url = e.options.lcm_url;
  e.live_opt.overrides = e.options.overrides;
  const std::vector<std::string> specs = split(e.policies);
  if (specs.empty()) throw gap::ConfigError("--policy", "policy", "no policy given");
  Progress progress{static_cast<int>(specs.size()) * e.plan.episodes * e.plan.seeds};
  std::vector<RolloutResult> all;
  for (const auto& spec : specs) {
    const std::string label = spec == "expert" ? "expert" : fs::path(spec).stem().string();
    LiveStack stack;
    auto r = run_live(label, spec, e.plan, e.live_opt, [&](const RolloutResult& x) { progress(x); }, &stack);
    all.insert(all.end(), r.begin(), r.end());
    std::fprintf(stderr, "%s: stack %s stopped (gap-launch exit %d), output in %s\n", label.c_str(),
                 stack.launch_file.c_str(), stack.launch_exit, stack.log_file.c_str());
  }
  const std::string table = markdown_table(all, e.table_title(", live"));
  if (gap::stop_requested()) {  // an interrupted run writes no results that look complete; the table is shown
    std::printf("%s\n", table.c_str());
    std::fprintf(stderr, "gap-eval: interrupted after %zu of %d rollouts; no results written to %s\n", all.size(),
                 progress.total, e.out.c_str());
    return 1;
  }
  write_table(e, all, table);
  std::printf("%s\nwrote %s/results.json and %s/results.md (%.1f s, live: real time, not deterministic)\n",
              table.c_str(), e.out.c_str(), e.out.c_str(), progress.seconds());
  return 0;
}

int run_intervention(const EvalCommand& e, const InterventionCommand& c, Evaluator& evaluator, const InferConfig& infer) {
  LoadedPolicy b = load_policy(c.base, infer), s = load_policy(c.other, infer);
  if (!b.backends.policy || !s.backends.policy) throw gap::ConfigError("--base/--switch", "policy", "needs checkpoints");
  const EvalPlan& plan = e.plan;
  Progress progress{(c.max_start / c.stride + 2) * e.plan.episodes * e.plan.seeds};
  auto report = [&](const RolloutResult& r) { progress(r); };
  std::vector<RolloutResult> all = evaluator.run(b.label, factory_for(b, infer), plan, report);
  const double base_success = success_cell(all, b.label, e.plan.task, e.plan.placement, e.plan.perturbation).mean_percent;
  std::vector<int> starts;
  std::vector<double> rates;
  nlohmann::json j{{"base", b.label}, {"switch", s.label}, {"window", c.window}, {"base_success_percent", base_success}};
  for (int start = 0; start <= c.max_start; start += c.stride) {
    const std::string label = s.label + "@" + std::to_string(start);
    auto r = evaluator.run(label,
                           intervention_actor(b.backends.policy.get(), b.backends.phase.get(), s.backends.policy.get(),
                                              s.backends.phase.get(), infer, start, c.window),
                           plan, report);
    const double rate = success_cell(r, label, e.plan.task, e.plan.placement, e.plan.perturbation).mean_percent;
    starts.push_back(start);
    rates.push_back(rate);
    j["windows"].push_back({{"start", start}, {"success_percent", rate}});
    all.insert(all.end(), r.begin(), r.end());
  }
  fs::create_directories(e.out);
  gap::StagedPath results(e.out + "/results.json"), png(e.out + "/intervention.png");
  write_results_json(results.temp(), all);
  plot_intervention(png.temp(), starts, rates, base_success,
                    "intervention: " + b.label + " with " + s.label + " for " + std::to_string(c.window) + " steps, " +
                        e.plan.task);
  gap::write_file_atomic(e.out + "/intervention.json", j.dump(2) + "\n");
  png.commit();
  results.commit();
  std::printf("%s\nwrote %s/intervention.json, %s/intervention.png, %s/results.json\n", j.dump(2).c_str(),
              e.out.c_str(), e.out.c_str(), e.out.c_str());
  return 0;
}

int run_lockstep_eval(const EvalCommand& e, Evaluator& evaluator, const InferConfig& infer) {
  std::vector<LoadedPolicy> loaded;
  for (const auto& spec : split(e.policies)) loaded.push_back(load_policy(spec, infer));
  if (loaded.empty()) throw gap::ConfigError("--policy", "policy", "no policy given");
  Progress progress{static_cast<int>(loaded.size()) * e.plan.episodes * e.plan.seeds};
  std::vector<RolloutResult> all;
  for (const auto& p : loaded) {
    auto r = evaluator.run(p.label, factory_for(p, infer), e.plan, [&](const RolloutResult& x) { progress(x); });
    all.insert(all.end(), r.begin(), r.end());
  }
  const std::string table = markdown_table(all, e.table_title(""));
  write_table(e, all, table);
  std::printf("%s\nwrote %s/results.json and %s/results.md (%.1f s)\n", table.c_str(), e.out.c_str(), e.out.c_str(),
              progress.seconds());
  return 0;
}

// The evaluation itself: configuration, then live, intervention or lockstep.
int run_eval(EvalCommand& e, const InterventionCommand& inter) {
  gap::ConfigSchema schema;
  gap::sim_bridge::SimConfig sim;
  gap::controller::ServoConfig servo;
  InferConfig infer;
  sim.bind(schema);
  servo.bind(schema);
  infer.bind(schema);
  if (!gap::apply_standard_options(e.options, schema)) return 0;
  // A missing checkpoint is a usage error, reported before anything is written (DIR is
  // created when there are results to put in it, or a live stack's files).
  for (const auto& spec : split(e.policies))
    if (spec != "expert" && !fs::is_regular_file(spec)) throw gap::ConfigError("--policy", "policy", "no checkpoint file: " + spec);
  if (e.live) {
    gap::require_directory("--config-dir", e.live_opt.config_dir);
    if (*inter.cmd) throw gap::ConfigError("--live", "intervention", "the intervention experiment runs in lockstep only");
    fs::create_directories(e.out);
    return run_live_eval(e);
  }
  gap::require_file("sim.robot", sim.robot);
  gap::require_file("servo.robot", servo.robot);
  gap::require_directory("sim.models_dir", sim.models_dir);
  const auto robot = gap::RobotModel::load(servo.robot);
  Evaluator evaluator(robot, sim, servo,
                      sim.camera.enabled ? gap::sim_bridge::osmesa_context_factory() : gap::sim_bridge::GlContextFactory{});
  return *inter.cmd ? run_intervention(e, inter, evaluator, infer) : run_lockstep_eval(e, evaluator, infer);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-eval: evaluate policies in simulation, in lockstep (gap-sim + gap-servo + the policy in one\n"
               "process over memq://: deterministic, inference included). Writes DIR/results.json and a\n"
               "paper-style table DIR/results.md (success mean +- std over seeds). --live runs the real processes\n"
               "instead (real time, not deterministic); `gap-eval probe` probes a policy's frozen visual features,\n"
               "`gap-eval reliance` measures how far its chunks follow the images versus the state.",
               "gap-eval"};
  EvalCommand eval;
  InterventionCommand inter;
  ProbeCommand probe;
  RelianceCommand reliance;
  add_eval_options(app, eval);
  add_intervention_command(app, inter);
  add_probe_command(app, probe);
  add_reliance_command(app, reliance);
  app.require_subcommand(0, 1);
  return gap::run_main(app, argc, argv, [&]() -> int {
    if (*reliance.cmd) return run_reliance_command(reliance, eval.options);
    if (*probe.cmd) return run_probe_command(probe, eval.options);
    return run_eval(eval, inter);
  });
}
