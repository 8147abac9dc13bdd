#pragma once
/// @file train_config.hpp
/// gap-train's configuration: config/train.toml ([dataset], [phases], [phases.cpd],
/// [phases.lstm], [policy], [policy.gap]) loaded through gap::ConfigSchema with `--config FILE`
/// and `--set key=value`; command-line flags override the file. Header-only so that the tests
/// check the schema and the policy options without libtorch.
///
/// [policy] is gap-train-policy's: TrainConfig::policy is its TrainOptions, bound once by
/// PolicyOptions (policy_options.hpp) to the keys here and to the flags of both `gap-train
/// policy` and gap-train-policy, which both load this whole file (every section is checked).

#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "gap/common/config.hpp"
#include "gap/trainer/cpd.hpp"
#include "gap/trainer/phase_lstm.hpp"
#include "policy_options.hpp"

namespace gap::trainer::app {

struct DatasetArgs {
  std::vector<std::string> logs;  ///< command line only
  std::string out;                ///< command line only
  bool all = false;
  std::vector<std::string> cameras = {"wrist=CAMERA_WRIST", "front=CAMERA_FRONT"};
  int width = 96, height = 96, horizon = 0;
  std::string source_prefix;
  double val_fraction = 0.1;
  int64_t split_seed = 0;
  bool no_progress = false;  ///< command line only
};

struct PhasesArgs {
  std::string data;  ///< command line only
  double alpha = CpdParams{}.alpha, beta = CpdParams{}.beta, penalty = CpdParams{}.penalty;
  int min_segment = CpdParams{}.min_segment;
  int cpd_threads = CpdParams{}.threads;
  bool cpd_prune = CpdParams{}.prune;
  bool cpd_float_filter = CpdParams{}.float_filter;
  std::string rho = "lstm";
  double fixed_rho = 0.5;
  double sigma = 3.0;
  bool noise = false, cotpc = false;
  int64_t noise_seed = 0;
  int tolerance = 3;
  LstmTrainOptions lstm;
  int64_t lstm_seed = 0;   ///< copied into lstm.seed
  std::string model_out;   ///< command line only
  int plot = -1;           ///< command line only
  std::string plot_out;    ///< command line only
};

struct TrainConfig {
  DatasetArgs dataset;
  PhasesArgs phases;
  trainer_policy::TrainOptions policy;  ///< [policy], [policy.gap]: gap-train policy, gap-train-policy
  std::unique_ptr<trainer_policy::PolicyOptions> policy_options;  ///< set by bind()

  TrainConfig() = default;
  TrainConfig(const TrainConfig&) = delete;  // policy_options points into policy
  TrainConfig& operator=(const TrainConfig&) = delete;

  /// Binds every key; the fields' current values are the defaults.
  void bind(ConfigSchema& s) {
    constexpr int64_t kMaxSeed = std::numeric_limits<int64_t>::max();
    DatasetArgs& d = dataset;
    s.add("dataset.all", &d.all, "keep unsuccessful episodes too (--all)");
    s.add("dataset.cameras", &d.cameras, "NAME=CHANNEL per camera (--cameras)");
    s.add("dataset.width", &d.width, 8, 1024, "stored image width [px] (--width)");
    s.add("dataset.height", &d.height, 8, 1024, "stored image height [px] (--height)");
    s.add("dataset.horizon", &d.horizon, 0, 1000, "chunk length L, 0: from the first chunk (--horizon)");
    s.add("dataset.source_prefix", &d.source_prefix, {}, "only POLICY_ACTION whose source starts with this (--source-prefix)");
    s.add("dataset.val_fraction", &d.val_fraction, 0.0, 0.9, "fraction of episodes for validation (--val-fraction)");
    s.add("dataset.split_seed", &d.split_seed, int64_t{0}, kMaxSeed, "seed of the train/validation split (--split-seed)");
    PhasesArgs& p = phases;
    s.add("phases.cpd.alpha", &p.alpha, 0.0, 100.0, "rotation weight in the CPD distance (--alpha)");
    s.add("phases.cpd.beta", &p.beta, 0.0, 100.0, "gripper-sign weight in the CPD distance (--beta)");
    s.add("phases.cpd.penalty", &p.penalty, 0.0, 1e6, "cost per segment (--penalty)");
    s.add("phases.cpd.min_segment", &p.min_segment, 1, 100000, "minimum segment length [ticks] (--min-segment)");
    s.add("phases.cpd.threads", &p.cpd_threads, 1, 2, "CPD threads per episode (--cpd-threads)");
    s.add("phases.cpd.prune", &p.cpd_prune, "exact pruning of provably worse segment starts (--no-prune: off)");
    s.add("phases.cpd.float_filter", &p.cpd_float_filter, "exact float32 pre-pass, AVX-512 (--no-float-filter: off)");
    s.add("phases.rho", &p.rho, {"lstm", "fixed", "smooth"}, "lstm | fixed | smooth (--rho)");
    s.add("phases.fixed_rho", &p.fixed_rho, 0.0, 1.0, "rho at CPD indices for rho = fixed (--fixed-rho)");
    s.add("phases.smooth_sigma", &p.sigma, 0.1, 1000.0, "Gaussian sigma [ticks] for rho = smooth (--smooth-sigma)");
    s.add("phases.noise", &p.noise, "inject the paper's noise into the CPD indices (--noise)");
    s.add("phases.noise_seed", &p.noise_seed, int64_t{0}, kMaxSeed, "seed of the noise injection (--noise-seed)");
    s.add("phases.cotpc", &p.cotpc, "CoTPC-style CPD on actions (--cotpc)");
    s.add("phases.tolerance", &p.tolerance, 0, 1000, "tolerance [ticks] for precision/recall (--tolerance)");
    LstmTrainOptions& l = p.lstm;
    s.add("phases.lstm.steps", &l.steps, 1, 10000000, "Adam updates when epochs = 0 (--steps)");
    s.add("phases.lstm.epochs", &l.epochs, 0, 100000, "passes over the windows, 0: from steps (--epochs)");
    s.add("phases.lstm.batch_size", &l.batch_size, 1, 1000000, "windows per Adam step (--batch-size)");
    s.add("phases.lstm.window", &l.window, 2, 100000, "truncated-BPTT window [ticks] (--window)");
    s.add("phases.lstm.burn_in", &l.burn_in, 0, 100000, "warm-up ticks per window, < window (--burn-in)");
    s.add("phases.lstm.hidden", &l.hidden, 1, 1024, "hidden units (--hidden)");
    s.add("phases.lstm.layers", &l.layers, 1, 8, "layers (--layers)");
    s.add("phases.lstm.lr", &l.lr, 1e-6, 1.0, "Adam learning rate (--lr)");
    s.add("phases.lstm.threads", &l.threads, 1, 256, "torch threads (--threads)");
    s.add("phases.lstm.seed", &p.lstm_seed, int64_t{0}, kMaxSeed, "torch seed (--seed)");
    policy_options = std::make_unique<trainer_policy::PolicyOptions>(policy, s);  // policy_options.hpp
  }
};

/// --config / --set / --print-config, shared by gap-train (all subcommands) and gap-train-policy.
struct ConfigArgs {
  std::string file;                    ///< --config FILE
  std::vector<std::string> overrides;  ///< --set key=value (repeatable)
  bool print_config = false;           ///< --print-config
};

inline void add_config_options(CLI::App& app, ConfigArgs& ca) {
  app.add_option("--config", ca.file, "Configuration file (TOML, e.g. config/train.toml); flags override it");
  app.add_option("--set", ca.overrides, "Override one configuration key: --set key=value (repeatable; value in TOML syntax)");
  app.add_flag("--print-config", ca.print_config, "Print the effective configuration as TOML and exit");
}

/// After a first `app.parse`: loads the configuration (file, then --set) into the fields the
/// flags are bound to, parses the command line again so that the flags given win, and writes
/// the spelled policy options back (PolicyOptions::finish). @throws ConfigError, CLI::ParseError
inline void load_then_flags(CLI::App& app, int argc, char** argv, ConfigSchema& schema, const ConfigArgs& ca,
                            TrainConfig& cfg) {
  schema.load(ca.file, ca.overrides);
  app.parse(argc, argv);
  cfg.policy_options->finish();
}

/// The --print-config text of `gap-train policy` and gap-train-policy: the effective
/// configuration, then the gap-train-policy command line it amounts to.
inline std::string policy_print_config(const ConfigSchema& schema, const TrainConfig& cfg) {
  std::string line = "# gap-train-policy";
  for (const auto& a : cfg.policy_options->command()) line += " " + a;
  return schema.to_toml() + line + "\n";
}

}  // namespace gap::trainer::app
