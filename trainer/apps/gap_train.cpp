// gap-train: offline training from LCM logs.
//   gap-train dataset --logs PATH... --out DS     logs -> dataset (docs/dataset-format.md)
//   gap-train phases  --data DS [...]             CPD + transition probability rho
//   gap-train policy  --data DS --out CKPT [...]  runs gap-train-policy (docs/policy.md), same options
//   gap-train probe   --policy CKPT --data DS     runs gap-train-probe (linear probe of z_v)
//   gap-train export  --format npz|lerobot --data DS --out DIR   for Python (docs/python.md)
// Configuration: --config config/train.toml, --set key=value; flags override the file
// (train_config.hpp). Exit codes: 0 ok, 1 failure, 2 usage / configuration error.
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <limits>
#include <sstream>
#include <vector>

#include "gap/common/app.hpp"
#include "gap/common/config.hpp"
#include "gap/common/log.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/export.hpp"
#include "gap/trainer/phase_lstm.hpp"
#include "gap/trainer/phases.hpp"
#include "gap/trainer/plot.hpp"
#include "gap/trainer/synthetic_log.hpp"
#include "train_config.hpp"

namespace fs = std::filesystem;
using namespace gap::trainer;
using gap::trainer::app::DatasetArgs;
using gap::trainer::app::PhasesArgs;

namespace {

class Progress {
 public:
  explicit Progress(bool enabled) : on_(enabled && ::isatty(2) != 0), t0_(std::chrono::steady_clock::now()) {}
  void operator()(uint64_t done, uint64_t total, uint64_t events) {
    if (!on_) return;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    const double mbs = s > 0 ? done / 1e6 / s : 0.0;
    const double frac = total > 0 ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
    const double eta = mbs > 0 ? (total - done) / 1e6 / mbs : 0.0;
    const int bar = static_cast<int>(30 * frac);
    std::fprintf(stderr, "\r[%.*s%*s] %5.1f%%  %llu events  %.1f MB/s  ETA %.0f s ", bar,
                 "##############################", 30 - bar, "", 100 * frac, static_cast<unsigned long long>(events),
                 mbs, eta);
  }
  void done() {
    if (on_) std::fprintf(stderr, "\n");
  }

 private:
  bool on_;
  std::chrono::steady_clock::time_point t0_;
};

int run_dataset(const DatasetArgs& a) {
  BuildOptions o;
  o.keep_unsuccessful = a.all;
  o.cameras.clear();
  for (const auto& c : a.cameras) {
    const auto eq = c.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == c.size())
      throw gap::ConfigError("--cameras", "cameras", "expected NAME=CHANNEL, got '" + c + "'");
    o.cameras.emplace_back(c.substr(0, eq), c.substr(eq + 1));
  }
  o.image_width = a.width;
  o.image_height = a.height;
  o.horizon = a.horizon;
  o.source_prefix = a.source_prefix;
  o.val_fraction = a.val_fraction;
  o.split_seed = static_cast<uint64_t>(a.split_seed);
  // A path that does not exist is a typo (exit 2), not an unreadable log; checked after the
  // configuration so that its errors come first.
  for (const auto& p : a.logs)
    if (!fs::exists(p)) throw gap::ConfigError("--logs", "logs", "no such file or directory: " + p);
  const auto files = expand_log_paths(a.logs);
  if (files.empty()) throw gap::ConfigError("--logs", "logs", "no log files found");
  Progress progress(!a.no_progress);
  const auto t0 = std::chrono::steady_clock::now();
  BuildReport r;
  try {
    r = build_dataset(files, a.out, o, [&](uint64_t d, uint64_t t, uint64_t e) { progress(d, t, e); });
  } catch (const NoEpisodeError& e) {  // a runtime failure: one line (the whole report with --log-level debug)
    progress.done();
    if (gap::log_level() <= gap::LogLevel::kDebug) std::cerr << e.report.to_text();
    const BuildReport& rep = e.report;
    std::string bad_files;
    if (rep.files_unreadable + rep.files_not_lcm + rep.truncated_files + rep.corrupt_regions > 0)
      bad_files = " (of " + std::to_string(rep.files) + " files: " + std::to_string(rep.files_unreadable) + " unreadable, " +
              std::to_string(rep.files_not_lcm) + " not LCM logs, " + std::to_string(rep.truncated_files) +
              " with a truncated tail, " + std::to_string(rep.corrupt_regions) + " corrupt regions)";
    std::fprintf(stderr, "gap-train dataset: %s%s; nothing written to %s\n", e.what(), bad_files.c_str(), a.out.c_str());
    return 1;
  }
  progress.done();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cerr << r.to_text();
  std::fprintf(stderr, "wrote %s in %.2f s (%.1f MB/s of log)\n", a.out.c_str(), s, s > 0 ? r.bytes / 1e6 / s : 0.0);
  auto j = nlohmann::json::parse(r.to_json());
  j["out"] = a.out;
  j["seconds"] = s;
  std::cout << j.dump() << std::endl;
  return 0;
}

DetectOptions detect_options(const PhasesArgs& a) {
  DetectOptions d;
  d.cpd.alpha = a.alpha;
  d.cpd.beta = a.beta;
  d.cpd.penalty = a.penalty;
  d.cpd.min_segment = a.min_segment;
  d.cpd.threads = a.cpd_threads;
  d.cpd.prune = a.cpd_prune;
  d.cpd.float_filter = a.cpd_float_filter;
  d.on_actions = a.cotpc;
  d.inject_noise = a.noise;
  d.noise_seed = static_cast<uint64_t>(a.noise_seed);
  d.tolerance = a.tolerance;
  return d;
}

// rho from the phase LSTM, trained on the train split's change points; the model is saved
// (its path and training summary go into `info`).
void rho_from_lstm(const PhasesArgs& a, const Dataset& ds, const std::vector<EpisodePhases>& phases,
                   std::vector<float>& rho, nlohmann::json& info) {
  std::vector<PhaseSequence> train;
  for (size_t e = 0; e < phases.size(); ++e)
    if (ds.episodes()[e].split == "train") train.push_back({ds.episode_states(e), phases[e].change_points});
  if (train.empty()) throw std::runtime_error("no training episodes in " + a.data);
  LstmTrainLog log;
  GAP_LOG_INFO("training the phase LSTM on %zu episodes (%d threads)", train.size(), a.lstm.threads);
  PhaseModel model = train_phase_lstm(train, ds.delta_stats(), a.lstm, &log);
  info["lstm"] = {{"hidden", a.lstm.hidden}, {"layers", a.lstm.layers}, {"epochs", log.loss.size()}, {"steps", a.lstm.steps}, {"lr", a.lstm.lr},
                  {"threads", a.lstm.threads}, {"seed", a.lstm.seed}, {"batch_size", a.lstm.batch_size},
                  {"window", a.lstm.window}, {"burn_in", a.lstm.burn_in}, {"weight_scale", a.lstm.weight_scale},
                  {"final_loss", log.loss.empty() ? 0.0 : log.loss.back()}, {"train_seconds", log.seconds},
                  {"episodes", train.size()}};
  model.info_json = nlohmann::json{{"dataset", a.data}, {"cpd", info["cpd"]}, {"lstm", info["lstm"]}}.dump();
  const std::string model_path = a.model_out.empty() ? (fs::path(a.data) / "phase_model.bin").string() : a.model_out;
  model.save(model_path);
  info["model"] = model_path;
  for (size_t e = 0; e < phases.size(); ++e) {
    const auto r = model.predict(ds.episode_states(e));
    std::copy(r.begin(), r.end(), rho.begin() + ds.episodes()[e].start);
  }
}

// rho by rule from the change points: a fixed value at each, or a Gaussian bump around each.
void rho_from_rule(const PhasesArgs& a, const Dataset& ds, const std::vector<EpisodePhases>& phases,
                   std::vector<float>& rho, nlohmann::json& info) {
  for (size_t e = 0; e < phases.size(); ++e) {
    const int len = static_cast<int>(ds.episodes()[e].length);
    const auto r = a.rho == "fixed" ? rho_fixed(len, phases[e].change_points, static_cast<float>(a.fixed_rho))
                                    : rho_smooth(len, phases[e].change_points, a.sigma);
    std::copy(r.begin(), r.end(), rho.begin() + ds.episodes()[e].start);
  }
  info["rho_params"] = {{"fixed_rho", a.fixed_rho}, {"smooth_sigma", a.sigma}};
}

// The peaks of rho scored against the expert's phases as the change points were: that is
// what the policy sees.
nlohmann::json score_rho_peaks(const PhasesArgs& a, const Dataset& ds, const std::vector<EpisodePhases>& phases,
                               const std::vector<float>& rho) {
  std::vector<EpisodePhases> peaks = phases;
  for (size_t e = 0; e < peaks.size(); ++e) {
    if (!peaks[e].has_expert) continue;
    const auto& ep = ds.episodes()[e];
    peaks[e].change_points = rho_peaks(rho.data() + ep.start, static_cast<int>(ep.length), 0.2f, a.min_segment);
    peaks[e].score = score_change_points(peaks[e].change_points, peaks[e].expert, a.tolerance);
  }
  return nlohmann::json::parse(score_json(ds, peaks, a.tolerance));
}

// --plot E: episode E's signals, rho, the change points and the expert's phases as a PNG.
std::string plot_phases(const PhasesArgs& a, const Dataset& ds, const std::vector<EpisodePhases>& phases,
                        const std::vector<float>& rho) {
  const auto e = static_cast<size_t>(a.plot);
  const auto& ep = ds.episodes()[e];
  const std::vector<float> r(rho.begin() + ep.start, rho.begin() + ep.start + ep.length);
  const std::string png = a.plot_out.empty() ? (fs::path(a.data) / ("phases_episode" + std::to_string(e) + ".png")).string()
                                             : a.plot_out;
  plot_episode(ds, e, r, phases[e].change_points, phases[e].expert, png, "rho: " + a.rho);
  return png;
}

int run_phases(const PhasesArgs& a) {
  if (a.rho != "lstm" && a.rho != "fixed" && a.rho != "smooth")
    throw gap::ConfigError("--rho", "rho", "expected lstm, fixed or smooth");
  gap::require_directory("--data", a.data, "manifest.json");  // a typo is a usage error; a corrupt dataset is not
  const Dataset ds = Dataset::open(a.data);
  if (a.plot >= 0 && static_cast<size_t>(a.plot) >= ds.episodes().size())  // before any work
    throw gap::ConfigError("--plot", "plot", "episode index out of range (dataset has " +
                                                  std::to_string(ds.episodes().size()) + ")");
  const auto phases = detect_phases(ds, detect_options(a));
  const auto n = static_cast<size_t>(ds.num_samples());
  std::vector<float> rho(n, 0.0f);
  std::vector<uint8_t> cpd(n, 0);
  for (size_t e = 0; e < phases.size(); ++e)
    for (int c : phases[e].change_points) cpd[static_cast<size_t>(ds.episodes()[e].start + c)] = 1;

  nlohmann::json info = {{"cpd",
                          {{"alpha", a.alpha}, {"beta", a.beta}, {"penalty", a.penalty}, {"min_segment", a.min_segment},
                           {"on", a.cotpc ? "actions (CoTPC-style cosine)" : "proprioception"},
                           {"noise_injected", a.noise}}},
                         {"rho", a.rho}};
  if (a.rho == "lstm")
    rho_from_lstm(a, ds, phases, rho, info);
  else
    rho_from_rule(a, ds, phases, rho, info);
  info["score_cpd"] = nlohmann::json::parse(score_json(ds, phases, a.tolerance));
  info["score_rho_peaks"] = score_rho_peaks(a, ds, phases, rho);
  size_t n_cp = 0;
  for (const auto& p : phases) n_cp += p.change_points.size();
  info["change_points"] = n_cp;
  write_phase_labels(a.data, rho, cpd, info.dump());
  if (a.plot >= 0) info["plot"] = plot_phases(a, ds, phases, rho);
  std::cout << info.dump() << std::endl;
  return 0;
}

/// `gap-train policy ...` runs gap-train-policy (beside this binary) with the effective
/// options as flags, `gap-train probe ...` gap-train-probe with its arguments as given:
/// both link libtorch's training code, which dataset and phases do not need. The policy
/// options were checked here (exit 2 before anything runs).
int exec_sibling(const char* name, const std::vector<std::string>& command) {
  const std::filesystem::path self = std::filesystem::canonical("/proc/self/exe");
  const std::string target = (self.parent_path() / name).string();
  std::vector<std::string> forward = command;
  std::vector<char*> args;
  args.push_back(const_cast<char*>(target.c_str()));
  for (auto& f : forward) args.push_back(f.data());
  args.push_back(nullptr);
  execv(target.c_str(), args.data());
  std::fprintf(stderr, "gap-train: cannot run %s: %s\n", target.c_str(), std::strerror(errno));
  return 1;
}

void add_dataset_command(CLI::App& app, DatasetArgs& da, CLI::App*& cmd) {
  cmd = app.add_subcommand(
      "dataset",
      "Build a dataset from LCM logs (files or directories, recursive): one episode per EPISODE start / stop "
      "(docs/RECORDING.md); no episode: exit 1, nothing written");
  CLI::App* ds = cmd;
  ds->fallthrough();
  ds->add_option("--logs", da.logs, "Log files or directories")->required();
  ds->add_option("--out", da.out, "Output dataset directory")->required();
  ds->add_flag("--all", da.all, "Keep unsuccessful episodes too");
  ds->add_option("--cameras", da.cameras, "NAME=CHANNEL per camera (default wrist=CAMERA_WRIST front=CAMERA_FRONT)");
  ds->add_option("--width", da.width, "Stored image width [px]")->check(CLI::Range(8, 1024));
  ds->add_option("--height", da.height, "Stored image height [px]")->check(CLI::Range(8, 1024));
  ds->add_option("--horizon", da.horizon, "Chunk length L (0: from the first chunk)")->check(CLI::Range(0, 1000));
  ds->add_option("--source-prefix", da.source_prefix, "Only POLICY_ACTION whose source starts with this (e.g. expert:)");
  ds->add_option("--val-fraction", da.val_fraction, "Fraction of episodes for validation")->check(CLI::Range(0.0, 0.9));
  ds->add_option("--split-seed", da.split_seed, "Seed of the train/validation split")
      ->check(CLI::Range(int64_t{0}, std::numeric_limits<int64_t>::max()));
  ds->add_flag("--no-progress", da.no_progress, "No progress bar");
}

/// `gap-train phases`: the flags that are not configuration keys as they are.
struct PhasesFlags {
  CLI::App* cmd = nullptr;
  bool no_prune = false, no_float_filter = false;
};

void add_cpd_options(CLI::App* ph, PhasesArgs& pa, PhasesFlags& f) {
  ph->add_option("--data", pa.data, "Dataset directory (gap-train dataset)")->required();
  ph->add_option("--alpha", pa.alpha, "Rotation weight in the CPD distance")->check(CLI::Range(0.0, 100.0));
  ph->add_option("--beta", pa.beta, "Gripper-sign weight in the CPD distance")->check(CLI::Range(0.0, 100.0));
  ph->add_option("--penalty", pa.penalty, "Cost per segment")->check(CLI::Range(0.0, 1e6));
  ph->add_option("--min-segment", pa.min_segment, "Minimum segment length [ticks]")->check(CLI::Range(1, 100000));
  ph->add_option("--cpd-threads", pa.cpd_threads, "CPD threads per episode (results unchanged)")->check(CLI::Range(1, 2));
  ph->add_flag("--no-prune", f.no_prune, "CPD without the exact lower-bound pruning (results unchanged)");
  ph->add_flag("--no-float-filter", f.no_float_filter, "CPD without the exact float32 pre-pass (results unchanged)");
  ph->add_option("--rho", pa.rho, "lstm | fixed (ablation: rho on CPD indices) | smooth (ablation: Gaussian)")
      ->check(CLI::IsMember({"lstm", "fixed", "smooth"}));
  ph->add_option("--fixed-rho", pa.fixed_rho, "rho at CPD indices for --rho fixed (paper: 0.3/0.5/0.7)")->check(CLI::Range(0.0, 1.0));
  ph->add_option("--smooth-sigma", pa.sigma, "Gaussian sigma [ticks] for --rho smooth")->check(CLI::Range(0.1, 1000.0));
  ph->add_flag("--noise", pa.noise, "Ablation: inject the paper's noise into the CPD indices");
  ph->add_option("--noise-seed", pa.noise_seed, "Seed of the noise injection")
      ->check(CLI::Range(int64_t{0}, std::numeric_limits<int64_t>::max()));
  ph->add_flag("--cotpc", pa.cotpc, "Ablation: CoTPC-style CPD (cosine distance on actions)");
  ph->add_option("--tolerance", pa.tolerance, "Tolerance [ticks] for precision/recall vs expert phases")->check(CLI::Range(0, 1000));
}

void add_phases_command(CLI::App& app, PhasesArgs& pa, PhasesFlags& f) {
  f.cmd = app.add_subcommand("phases", "Change point detection and the transition probability rho");
  CLI::App* ph = f.cmd;
  ph->fallthrough();
  add_cpd_options(ph, pa, f);
  ph->add_option("--epochs", pa.lstm.epochs, "LSTM passes over the windows (0: from --steps)")->check(CLI::Range(0, 100000));
  ph->add_option("--steps", pa.lstm.steps, "LSTM Adam updates when --epochs is 0")->check(CLI::Range(1, 10000000));
  ph->add_option("--batch-size", pa.lstm.batch_size, "Windows per Adam step")->check(CLI::Range(1, 1000000));
  ph->add_option("--window", pa.lstm.window, "LSTM truncated-BPTT window [ticks]")->check(CLI::Range(2, 100000));
  ph->add_option("--burn-in", pa.lstm.burn_in, "Warm-up ticks per window (< window)")->check(CLI::Range(0, 100000));
  ph->add_option("--hidden", pa.lstm.hidden, "LSTM hidden units")->check(CLI::Range(1, 1024));
  ph->add_option("--layers", pa.lstm.layers, "LSTM layers")->check(CLI::Range(1, 8));
  ph->add_option("--lr", pa.lstm.lr, "Adam learning rate")->check(CLI::Range(1e-6, 1.0));
  ph->add_option("--threads", pa.lstm.threads, "Torch threads")->check(CLI::Range(1, 256));
  ph->add_option("--seed", pa.lstm_seed, "Torch seed")->check(CLI::Range(int64_t{0}, std::numeric_limits<int64_t>::max()));
  ph->add_option("--model-out", pa.model_out, "Phase model file (default DS/phase_model.bin)");
  ph->add_option("--plot", pa.plot, "Also write a PNG of this episode (index into the dataset)")->check(CLI::Range(0, 100000000));
  ph->add_option("--plot-out", pa.plot_out, "PNG path (default DS/phases_episode<N>.png)");
}

/// `gap-train synthetic`.
struct SyntheticCommand {
  CLI::App* cmd = nullptr;
  SyntheticLogSpec spec;
  std::string out;
};

void add_synthetic_command(CLI::App& app, SyntheticCommand& c) {
  c.cmd = app.add_subcommand("synthetic", "Write a synthetic demonstration log with known switches (to try the pipeline)");
  CLI::App* sl = c.cmd;
  SyntheticLogSpec& sy = c.spec;
  sl->fallthrough();
  sl->add_option("--out", c.out, "Log file to write")->required();
  sl->add_option("--episodes", sy.episodes, "Episodes")->check(CLI::Range(1, 100000));
  sl->add_option("--min-ticks", sy.min_ticks, "Shortest episode [ticks]")->check(CLI::Range(10, 100000));
  sl->add_option("--max-ticks", sy.max_ticks, "Longest episode [ticks]")->check(CLI::Range(10, 100000));
  sl->add_option("--state-rate", sy.state_rate_hz, "ARM_STATE rate [Hz]")->check(CLI::IsMember({10, 20, 50, 100, 200, 250, 500, 1000}));
  sl->add_option("--width", sy.image_width, "Frame width [px]")->check(CLI::Range(8, 4096));
  sl->add_option("--height", sy.image_height, "Frame height [px]")->check(CLI::Range(8, 4096));
  sl->add_flag("--jpeg", sy.jpeg, "JPEG frames instead of rgb8");
  sl->add_option("--seed", sy.seed, "Random seed");
}

int run_synthetic(const SyntheticCommand& c) {
  if (c.spec.max_ticks < c.spec.min_ticks) throw gap::ConfigError("--max-ticks", "max_ticks", "must be >= --min-ticks");
  const auto truth = write_synthetic_log(c.out, c.spec);
  std::cout << nlohmann::json{{"out", c.out}, {"episodes", truth.size()}}.dump() << std::endl;
  return 0;
}

/// `gap-train export` (export.hpp).
struct ExportCommand {
  CLI::App* cmd = nullptr;
  ExportOptions options;
  std::string data, out;
  bool no_videos = false;
};

void add_export_command(CLI::App& app, ExportCommand& c) {
  c.cmd = app.add_subcommand("export", "Export a dataset for Python: npz (one file per episode) or lerobot "
                                       "(LeRobot v2.0: parquet data + mp4 videos; docs/python.md)");
  c.cmd->fallthrough();
  c.cmd->add_option("--format", c.options.format, "npz | lerobot")->required()->check(CLI::IsMember({"npz", "lerobot"}));
  c.cmd->add_option("--data", c.data, "Dataset directory (gap-train dataset)")->required();
  c.cmd->add_option("--out", c.out, "Output directory (must not exist)")->required();
  c.cmd->add_flag("--no-videos", c.no_videos, "lerobot: no camera streams (no mp4; --format npz keeps the frames)");
}

int run_export(ExportCommand& c) {
  c.options.videos = !c.no_videos;
  gap::require_directory("--data", c.data, "manifest.json");
  try {
    std::cout << export_dataset(c.data, c.out, c.options).to_json() << std::endl;
  } catch (const std::invalid_argument& e) {  // an existing --out, odd frame sizes: usage errors
    std::fprintf(stderr, "gap-train: %s\n", e.what());
    return gap::kExitConfigError;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-train: datasets from LCM logs, phase estimation (CPD + rho), policy training", "gap-train"};
  app.require_subcommand(1);
  std::string log_level = "info";
  app.add_option("--log-level", log_level, "debug | info | warn | error")->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  gap::trainer::app::ConfigArgs ca;
  gap::trainer::app::add_config_options(app, ca);
  // The configuration binds the same fields as the flags: the file is loaded after parsing,
  // then the command line is parsed again so that the flags given win.
  gap::trainer::app::TrainConfig cfg;
  gap::ConfigSchema schema;
  cfg.bind(schema);
  CLI::App* ds = nullptr;
  add_dataset_command(app, cfg.dataset, ds);
  PhasesFlags phases;
  add_phases_command(app, cfg.phases, phases);
  // gap-train-policy's options, bound as there (policy_options.hpp); run by exec_sibling.
  CLI::App* po = app.add_subcommand("policy", "Train a vision-proprioception policy with GAP or a baseline (runs gap-train-policy)");
  po->fallthrough();
  cfg.policy_options->add_flags(*po);
  SyntheticCommand synthetic;
  add_synthetic_command(app, synthetic);
  ExportCommand exporter;
  add_export_command(app, exporter);
  CLI::App* probe = app.add_subcommand("probe", "Linear probe of a policy's frozen visual features z_v (runs gap-train-probe; "
                                                 "`gap-train probe --help` lists its options)");
  probe->prefix_command();
  probe->set_help_flag();  // --help goes to gap-train-probe
  app.footer("Configuration keys (--config FILE, --set key=value; config/train.toml):\n" + schema.describe());

  return gap::run_main(app, argc, argv, [&]() {
    gap::trainer::app::load_then_flags(app, argc, argv, schema, ca, cfg);  // the flags given override the file
    PhasesArgs& pa = cfg.phases;
    if (phases.no_prune) pa.cpd_prune = false;
    if (phases.no_float_filter) pa.cpd_float_filter = false;
    pa.lstm.seed = static_cast<uint64_t>(pa.lstm_seed);
    if (ca.print_config) {  // for policy, also the gap-train-policy command it would run
      std::fputs(po->parsed() ? gap::trainer::app::policy_print_config(schema, cfg).c_str() : schema.to_toml().c_str(), stdout);
      return 0;
    }
    if (po->parsed()) return exec_sibling("gap-train-policy", cfg.policy_options->command());
    if (probe->parsed()) return exec_sibling("gap-train-probe", probe->remaining());
    gap::LogLevel level;
    if (gap::parse_log_level(log_level, &level)) gap::set_log_level(level);
    if (ds->parsed()) return run_dataset(cfg.dataset);
    if (synthetic.cmd->parsed()) return run_synthetic(synthetic);
    if (exporter.cmd->parsed()) return run_export(exporter);
    return run_phases(pa);
  });
}
