#pragma once
/// @file train_config.hpp
/// gap-train's configuration: config/train.toml ([dataset], [phases], [phases.cpd],
/// [phases.lstm], [policy], [policy.gap]) loaded through gap::ConfigSchema with `--config FILE`
/// and `--set key=value`; command-line flags override the file. Header-only so that the tests
/// check the schema and the policy pass-through without libtorch.
///
/// `gap-train policy` runs gap-train-policy: when a configuration is given (`--config` or
/// `--set`), every [policy] key becomes that program's flag (file value, else the default
/// below, which equals gap-train-policy's), except the flags given on the command line.

#include <cstdint>
#include <limits>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/trainer/cpd.hpp"
#include "gap/trainer/phase_lstm.hpp"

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

/// The [policy] section: gap-train-policy's training options that are not per run (data, out,
/// resume, ranks, phase model stay on the command line). Defaults = gap-train-policy's.
struct PolicyConfig {
  std::string method = "gap", fusion = "concat", preset = "cpu-small";
  int epochs = 100, batch = 128;
  double lr = 3e-4, weight_decay = 0.0;
  int64_t seed = 0;
  std::string device = "cpu";
  int threads = 0, loader_threads = 2, augment_shift = -1;
  std::string action_frame = "relative";
  double mask_prob = -1.0;   ///< < 0: the method's default (0.3)
  double aux_weight = -1.0;  ///< < 0: the method's default (0.1)
  int max_steps_per_epoch = 0;
  double gap_lambda = 0.3, gap_fraction = 0.5;
  std::string gap_formula = "linear", gap_apply = "grad", gap_reduce = "sample";
};

struct TrainConfig {
  DatasetArgs dataset;
  PhasesArgs phases;
  PolicyConfig policy;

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
    PolicyConfig& c = policy;
    s.add("policy.method", &c.method, {"vision", "concat", "gap", "mask", "aux"}, "--method");
    s.add("policy.fusion", &c.fusion, {"concat", "sum", "film"}, "--fusion");
    s.add("policy.preset", &c.preset, {"paper", "cpu-small"}, "--preset");
    s.add("policy.epochs", &c.epochs, 1, 1000000, "--epochs");
    s.add("policy.batch", &c.batch, 1, 1000000, "global batch size (--batch)");
    s.add("policy.lr", &c.lr, 1e-8, 1.0, "Adam learning rate (--lr)");
    s.add("policy.weight_decay", &c.weight_decay, 0.0, 1.0, "Adam weight decay (--weight-decay)");
    s.add("policy.seed", &c.seed, int64_t{0}, kMaxSeed, "--seed");
    s.add("policy.device", &c.device, {}, "cpu | cuda[:N] (--device)");
    s.add("policy.threads", &c.threads, 0, 1024, "intra-op threads, 0: cores / local ranks (--threads)");
    s.add("policy.loader_threads", &c.loader_threads, 0, 64, "background batch workers (--loader-threads)");
    s.add("policy.augment_shift", &c.augment_shift, -1, 64, "random shift [px], 0: off, -1: 4 px per 96 px of input (--augment-shift)");
    s.add("policy.action_frame", &c.action_frame, {"relative", "relative_pose", "absolute"}, "--action-frame");
    s.add("policy.mask_prob", &c.mask_prob, -1.0, 1.0, "method mask: drop probability, < 0: default 0.3 (--mask-prob)");
    s.add("policy.aux_weight", &c.aux_weight, -1.0, 1000.0, "method aux: loss weight, < 0: default 0.1 (--aux-weight)");
    s.add("policy.max_steps_per_epoch", &c.max_steps_per_epoch, 0, 1000000000, "0: all (--max-steps-per-epoch)");
    s.add("policy.gap.lambda", &c.gap_lambda, 0.0, 10.0, "GAP lambda (--gap-lambda)");
    s.add("policy.gap.fraction", &c.gap_fraction, 0.0, 1.0, "fraction of training with GAP active (--gap-fraction)");
    s.add("policy.gap.formula", &c.gap_formula, {"eq5", "linear"}, "eq5: lambda(1-rho) | linear: 1-lambda rho (--gap-formula)");
    s.add("policy.gap.apply", &c.gap_apply, {"grad", "lr", "both"}, "--gap-apply");
    s.add("policy.gap.reduce", &c.gap_reduce, {"sample", "batch"}, "--gap-reduce");
  }
};

namespace detail {
inline std::string num(double v) {  // the shortest text that reads back as v
  char buf[32];
  for (int digits = 1; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}
}  // namespace detail

/// gap-train-policy's flags for the [policy] section, in key order.
inline std::vector<std::pair<std::string, std::string>> policy_flags(const PolicyConfig& c) {
  using detail::num;
  std::vector<std::pair<std::string, std::string>> f = {
      {"--method", c.method},
      {"--fusion", c.fusion},
      {"--preset", c.preset},
      {"--epochs", std::to_string(c.epochs)},
      {"--batch", std::to_string(c.batch)},
      {"--lr", num(c.lr)},
      {"--weight-decay", num(c.weight_decay)},
      {"--seed", std::to_string(c.seed)},
      {"--device", c.device},
      {"--threads", std::to_string(c.threads)},
      {"--loader-threads", std::to_string(c.loader_threads)},
      {"--augment-shift", std::to_string(c.augment_shift)},
      {"--action-frame", c.action_frame}};
  if (c.mask_prob >= 0) f.emplace_back("--mask-prob", num(c.mask_prob));
  if (c.aux_weight >= 0) f.emplace_back("--aux-weight", num(c.aux_weight));
  f.emplace_back("--max-steps-per-epoch", std::to_string(c.max_steps_per_epoch));
  f.emplace_back("--gap-lambda", num(c.gap_lambda));
  f.emplace_back("--gap-fraction", num(c.gap_fraction));
  f.emplace_back("--gap-formula", c.gap_formula);
  f.emplace_back("--gap-apply", c.gap_apply);
  f.emplace_back("--gap-reduce", c.gap_reduce);
  return f;
}

/// gap-train's own configuration options, taken out of an argument list.
struct ConfigArgs {
  std::string file;                    ///< --config FILE
  std::vector<std::string> overrides;  ///< --set key=value (repeatable)
  bool print_config = false;           ///< --print-config
  std::vector<std::string> rest;       ///< everything else, in order
  bool any() const { return !file.empty() || !overrides.empty(); }
};

/// Splits --config / --set (as `--opt VALUE` or `--opt=VALUE`) and --print-config from `args`.
/// @throws ConfigError when a value is missing.
inline ConfigArgs split_config_args(const std::vector<std::string>& args) {
  ConfigArgs r;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--print-config") {
      r.print_config = true;
      continue;
    }
    bool matched = false;
    for (const char* name : {"--config", "--set"}) {
      const std::string n = name;
      std::string value;
      if (a == n) {
        if (i + 1 >= args.size()) throw ConfigError("command line", n, "needs a value");
        value = args[++i];
      } else if (a.compare(0, n.size() + 1, n + "=") == 0) {
        value = a.substr(n.size() + 1);
      } else {
        continue;
      }
      matched = true;
      if (n == "--config") {
        if (value.empty()) throw ConfigError("command line", n, "needs a file name");
        r.file = value;
      } else {
        r.overrides.push_back(value);
      }
      break;
    }
    if (!matched) r.rest.push_back(a);
  }
  return r;
}

/// gap-train-policy's arguments: the [policy] flags the user did not give (only when a
/// configuration was given, see the file comment), then the user's arguments.
inline std::vector<std::string> policy_command(const PolicyConfig& c, bool from_config, const std::vector<std::string>& user) {
  std::vector<std::string> out;
  if (from_config) {
    for (const auto& [flag, value] : policy_flags(c)) {
      bool given = false;
      for (const auto& u : user)
        if (u == flag || u.compare(0, flag.size() + 1, flag + "=") == 0) given = true;
      if (given) continue;
      out.push_back(flag);
      out.push_back(value);
    }
  }
  out.insert(out.end(), user.begin(), user.end());
  return out;
}

}  // namespace gap::trainer::app
