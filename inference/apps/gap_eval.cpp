// gap-eval: paper-style evaluation in lockstep (docs/inference.md).
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "gap/common/app.hpp"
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
  p.x_min = 0;
  p.x_max = starts.empty() ? 1 : std::max(1, starts.back());
  p.y_min = 0;
  p.y_max = 100;
  p.y_ticks = {0, 25, 50, 75, 100};
  p.x_ticks.assign(starts.begin(), starts.end());
  p.hlines.push_back({base_success, {200, 0, 0}, 1, false, "base alone"});  // every field: -Wextra
  gap::plot::Series s;
  s.color = {0, 80, 200};
  s.x.assign(starts.begin(), starts.end());
  s.y = success;
  s.markers = true;
  p.series = {s};
  gap::plot::Figure fig(640, 400);
  fig.draw(p, 60, 40, 560, 310);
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
  c->add_option("--policy", r.opt.policy, "Checkpoint (gap-train policy)")->required();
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

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-eval: evaluate policies in simulation, in lockstep (gap-sim + gap-servo + the policy in one\n"
               "process over memq://: deterministic, inference included). Writes DIR/results.json and a\n"
               "paper-style table DIR/results.md (success mean +- std over seeds). --live runs the real processes\n"
               "instead (real time, not deterministic); `gap-eval probe` probes a policy's frozen visual features,\n"
               "`gap-eval reliance` measures how far its chunks follow the images versus the state.",
               "gap-eval"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  std::string policies, task = "pick_place", placement = "id", perturb, out = "eval";
  int episodes = 10, seeds = 1;
  int64_t seed_base = 100000;
  app.add_option("--policy", policies, "Checkpoints, comma-separated; 'expert' for the scripted expert")->required();
  app.add_option("--task", task, "Task")->capture_default_str();
  app.add_option("--episodes", episodes, "Rollouts per seed")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--seeds", seeds, "Evaluation seeds")->check(CLI::Range(1, 1000))->capture_default_str();
  app.add_option("--seed-base", seed_base, "First placement seed")->capture_default_str();
  app.add_option("--placement", placement, "id | ood")->check(CLI::IsMember({"id", "ood"}))->capture_default_str();
  app.add_option("--perturb", perturb, "table-color | object-color | lighting")
      ->check(CLI::IsMember({"", "table-color", "object-color", "lighting"}));
  app.add_option("--out", out, "Output directory")->capture_default_str();
  std::string record;
  app.add_option("--record", record,
                 "Lockstep: write one LCM log per rollout into this directory (every message, sim time; "
                 "gap-train dataset --all reads them back)");
  double time_limit = 0.0;
  app.add_option("--time-limit", time_limit, "Rollout time limit [s of sim time]; 0: the task's own")
      ->check(CLI::Range(0.0, 3600.0))
      ->capture_default_str();
  bool live = false;
  LiveOptions live_opt;
  app.add_flag("--live", live,
               "Run the real processes (gap-sim in real time, gap-servo, gap-infer or gap-expert) under gap-launch on a "
               "private udpm:// URL (--lcm-url to choose one) and drive the episodes over SIM_CONTROL / EPISODE; "
               "not deterministic. --set keys are passed to the process they belong to");
  app.add_option("--config-dir", live_opt.config_dir, "--live: directory of sim.toml, servo.toml, infer.toml, expert.toml")
      ->capture_default_str();
  app.add_option("--ready-timeout", live_opt.ready_timeout_s, "--live: seconds for the stack to come up")
      ->check(CLI::Range(1.0, 3600.0))
      ->capture_default_str();

  auto* inter = app.add_subcommand("intervention",
                                   "The paper's intervention experiment: run --base; replace its actions by --switch's "
                                   "for one --window-step window; success vs window position, with a PNG plot");
  std::string base, other;
  int window = 10, window_stride = 10, max_start = 80;
  inter->add_option("--base", base, "Base policy checkpoint (e.g. vision-only)")->required();
  inter->add_option("--switch", other, "Policy whose actions replace the base's in the window")->required();
  inter->add_option("--window", window, "Window length [policy steps]")->check(CLI::Range(1, 1000))->capture_default_str();
  inter->add_option("--stride", window_stride, "Distance between window starts")->check(CLI::Range(1, 1000))->capture_default_str();
  inter->add_option("--max-start", max_start, "Last window start")->check(CLI::Range(0, 100000))->capture_default_str();
  auto* probe = app.add_subcommand(
      "probe",
      "Linear probing of the frozen visual branch (the paper's appendix): extract the policy's vision-chunk output z_v "
      "for every dataset sample, train a head on z_v alone to predict the normalised action chunk on the train split, "
      "report its MSE on the val split next to the same probe on z_s, a predict-the-mean baseline and the policy "
      "itself. Writes DIR/probe.json and prints a table");
  ProbeOptions probe_opt;
  std::string probe_out = "probe";
  bool no_proprio = false;
  probe->add_option("--policy", probe_opt.policy, "Checkpoint (gap-train policy)")->required();
  probe->add_option("--data", probe_opt.data, "Dataset (normally the policy's own: train split trains, val split evaluates)")
      ->required();
  probe->add_option("--epochs", probe_opt.epochs, "Probe training epochs")->check(CLI::Range(1, 100000))->capture_default_str();
  probe->add_option("--head", probe_opt.head, "linear | mlp (the policy head's shape)")
      ->check(CLI::IsMember({"linear", "mlp"}))
      ->capture_default_str();
  probe->add_option("--batch", probe_opt.batch, "Probe batch")->check(CLI::Range(1, 1000000))->capture_default_str();
  probe->add_option("--lr", probe_opt.lr, "Adam learning rate")->check(CLI::Range(1e-8, 10.0))->capture_default_str();
  probe->add_option("--weight-decay", probe_opt.weight_decay, "Adam weight decay")->check(CLI::Range(0.0, 10.0))->capture_default_str();
  probe->add_option("--seed", probe_opt.seed, "Seed of the probe's initialisation and shuffling")->capture_default_str();
  probe->add_option("--threads", probe_opt.threads, "Torch threads")->check(CLI::Range(1, 256))->capture_default_str();
  probe->add_option("--device", probe_opt.device, "Device of the frozen policy (cpu | cuda)")->capture_default_str();
  probe->add_flag("--no-proprio", no_proprio, "Do not probe the proprioception features");
  probe->add_option("--eval-data", probe_opt.eval_data,
                    "A second dataset (e.g. collected with --placement ood) to evaluate the trained probes on, all samples");
  probe->add_option("--out", probe_out, "Output directory")->capture_default_str();
  probe->fallthrough();  // --log-level etc. after the subcommand too
  RelianceCommand reliance;
  add_reliance_command(app, reliance);
  app.require_subcommand(0, 1);
  // --policy is not needed for the intervention subcommand.
  app.get_option("--policy")->required(false);

  return gap::run_main(app, argc, argv, [&]() -> int {
    if (*reliance.cmd) return run_reliance_command(reliance, options);
    if (*probe) {
      probe_opt.proprio = !no_proprio;
      gap::ConfigSchema none;  // the probe has no configuration keys; this applies --log-level
      if (!gap::apply_standard_options(options, none)) return 0;
      const ProbeResult r = run_probe(probe_opt, [](const char* line) { GAP_LOG_INFO("%s", line); });
      fs::create_directories(probe_out);
      const std::string path = probe_out + "/probe.json";
      std::ofstream f(path);
      f << probe_json(r) << "\n";
      if (!f) throw std::runtime_error("cannot write " + path);
      std::printf("%s\n%s probe of %s on %s (%lld train / %lld val samples); weights %s; wrote %s\n",
                  probe_table(r).c_str(), probe_opt.head.c_str(), probe_opt.policy.c_str(), probe_opt.data.c_str(),
                  static_cast<long long>(r.train_samples), static_cast<long long>(r.val_samples),
                  r.weights_digest_before == r.weights_digest_after ? "unchanged (frozen)" : "CHANGED", path.c_str());
      return r.weights_digest_before == r.weights_digest_after ? 0 : 1;
    }
    gap::ConfigSchema schema;
    gap::sim::SimConfig sim;
    gap::controller::ServoConfig servo;
    InferConfig infer;
    sim.bind(schema);
    servo.bind(schema);
    infer.bind(schema);
    if (!gap::apply_standard_options(options, schema)) return 0;
    fs::create_directories(out);
    EvalPlan plan;
    plan.task = task;
    plan.episodes = episodes;
    plan.seeds = seeds;
    plan.seed_base = seed_base;
    plan.placement = placement;
    plan.perturbation = perturb;
    plan.time_limit_s = time_limit;
    plan.record_dir = record;
    if (live) {
      if (!record.empty()) throw gap::ConfigError("--live", "record", "--record is for lockstep runs (record a live stack with gap-record)");
      if (*inter) throw gap::ConfigError("--live", "intervention", "the intervention experiment runs in lockstep only");
      if (gap::sim::find_task(task) == nullptr) throw gap::ConfigError("--task", "task", "unknown task '" + task + "'");
      gap::install_stop_signal_handlers();
      live_opt.work_dir = out + "/live";
      live_opt.lcm_url = options.lcm_url;
      live_opt.overrides = options.overrides;
      const std::vector<std::string> specs = split(policies);
      if (specs.empty()) throw gap::ConfigError("--policy", "policy", "no policy given");
      const int total = static_cast<int>(specs.size()) * episodes * seeds;
      int done = 0;
      const int64_t t0 = gap::monotonic_us();
      std::vector<RolloutResult> all;
      for (const auto& spec : specs) {
        const std::string label = spec == "expert" ? "expert" : fs::path(spec).stem().string();
        LiveStack stack;
        auto r = run_live(label, spec, plan, live_opt, [&](const RolloutResult& x) {
          print_progress(x, ++done, total, (gap::monotonic_us() - t0) * 1e-6);
        }, &stack);
        all.insert(all.end(), r.begin(), r.end());
        std::fprintf(stderr, "%s: stack %s stopped (gap-launch exit %d), output in %s\n", label.c_str(),
                     stack.launch_file.c_str(), stack.launch_exit, stack.log_file.c_str());
      }
      write_results_json(out + "/results.json", all);
      const std::string table =
          markdown_table(all, task + " (" + placement + (perturb.empty() ? "" : ", " + perturb) + ", live)");
      std::ofstream(out + "/results.md") << table;
      std::printf("%s\nwrote %s/results.json and %s/results.md (%.1f s, live: real time, not deterministic)\n",
                  table.c_str(), out.c_str(), out.c_str(), (gap::monotonic_us() - t0) * 1e-6);
      return gap::stop_requested() ? 1 : 0;
    }
    const auto robot = gap::RobotModel::load(servo.robot);
    Evaluator evaluator(robot, sim, servo, sim.camera.enabled ? gap::sim::osmesa_context_factory() : gap::sim::GlContextFactory{});
    const int64_t t0 = gap::monotonic_us();

    if (*inter) {
      LoadedPolicy b = load_policy(base, infer), s = load_policy(other, infer);
      if (!b.backends.policy || !s.backends.policy) throw gap::ConfigError("--base/--switch", "policy", "needs checkpoints");
      const int total = (max_start / window_stride + 2) * episodes * seeds;
      int done = 0;
      auto progress = [&](const RolloutResult& r) { print_progress(r, ++done, total, (gap::monotonic_us() - t0) * 1e-6); };
      std::vector<RolloutResult> all = evaluator.run(b.label, factory_for(b, infer), plan, progress);
      const double base_success = success_cell(all, b.label, task, placement, perturb).mean_percent;
      std::vector<int> starts;
      std::vector<double> rates;
      nlohmann::json j;
      j["base"] = b.label;
      j["switch"] = s.label;
      j["window"] = window;
      j["base_success_percent"] = base_success;
      for (int start = 0; start <= max_start; start += window_stride) {
        const std::string label = s.label + "@" + std::to_string(start);
        auto r = evaluator.run(label, intervention_actor(b.backends.policy.get(), b.backends.phase.get(),
                                                         s.backends.policy.get(), s.backends.phase.get(), infer, start,
                                                         window),
                               plan, progress);
        const double rate = success_cell(r, label, task, placement, perturb).mean_percent;
        starts.push_back(start);
        rates.push_back(rate);
        j["windows"].push_back({{"start", start}, {"success_percent", rate}});
        all.insert(all.end(), r.begin(), r.end());
      }
      write_results_json(out + "/results.json", all);
      std::ofstream(out + "/intervention.json") << j.dump(2) << "\n";
      plot_intervention(out + "/intervention.png", starts, rates, base_success,
                        "intervention: " + b.label + " with " + s.label + " for " + std::to_string(window) + " steps, " + task);
      std::printf("%s\nwrote %s/intervention.json, %s/intervention.png, %s/results.json\n", j.dump(2).c_str(),
                  out.c_str(), out.c_str(), out.c_str());
      return 0;
    }

    std::vector<LoadedPolicy> loaded;
    for (const auto& spec : split(policies)) loaded.push_back(load_policy(spec, infer));
    if (loaded.empty()) throw gap::ConfigError("--policy", "policy", "no policy given");
    const int total = static_cast<int>(loaded.size()) * episodes * seeds;
    int done = 0;
    std::vector<RolloutResult> all;
    for (const auto& p : loaded) {
      auto r = evaluator.run(p.label, factory_for(p, infer), plan, [&](const RolloutResult& x) {
        print_progress(x, ++done, total, (gap::monotonic_us() - t0) * 1e-6);
      });
      all.insert(all.end(), r.begin(), r.end());
    }
    write_results_json(out + "/results.json", all);
    const std::string table = markdown_table(all, task + " (" + placement + (perturb.empty() ? "" : ", " + perturb) + ")");
    std::ofstream(out + "/results.md") << table;
    std::printf("%s\nwrote %s/results.json and %s/results.md (%.1f s)\n", table.c_str(), out.c_str(), out.c_str(),
                (gap::monotonic_us() - t0) * 1e-6);
    return 0;
  });
}
