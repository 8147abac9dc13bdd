#pragma once
/// @file policy_options.hpp
/// The options of policy training, each declared once (PolicyOptions::declare below): its
/// config key in train.toml ([policy], [policy.gap]; none for per-run options), its flag, its
/// help and its range or allowed values; its default is the field's initial value in
/// gap::trainer_policy::TrainOptions (config.hpp). `gap-train policy` and gap-train-policy
/// both bind their command line and their config schema through this class, so they take the
/// same options with the same defaults. Header-only and torch-free (CLI11 and ConfigSchema):
/// gap-train and the config tests use it without libtorch's training code.
///
/// Adding an option: one `num` / `choice` / `spelled` / `text` / `sw` line in declare()
/// (plus the TrainOptions field that training reads, if it is new).

#include <CLI/CLI.hpp>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <functional>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "gap/common/config.hpp"
// gap-train does not link gap::trainer_policy (libtorch's training code); this header is
// torch-free, so it is included by path.
#include "../policy/include/gap/trainer_policy/config.hpp"

namespace gap::trainer_policy {

/// The shortest decimal text that reads back as `v` (flags forwarded to gap-train-policy).
inline std::string shortest_text(double v) {
  char buf[32];
  for (int digits = 1; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

class PolicyOptions {
 public:
  /// What one declaration says (for --help, the forwarded command and the tests).
  struct Option {
    std::string key;   ///< dotted config key; empty: command line only
    std::string flag;  ///< "--gap-lambda"
    std::string help;
    enum class Kind { kInt, kDouble, kString, kSwitch } kind = Kind::kInt;
    double min = 0, max = 0;            ///< kInt, kDouble
    std::vector<std::string> choices;   ///< kString; empty: any
    bool required = false;              ///< command line only: must be given
    std::string default_text;           ///< the value at declaration
    std::function<std::string()> text;  ///< the current value as the flag's argument ("1" / "" for a switch)
    std::function<CLI::Option*(CLI::App&, const std::string& help)> add_flag;
    std::string flag_help() const { return key.empty() ? help : help + " (config " + key + ")"; }
    std::string key_help() const { return help + " (" + flag + ")"; }
  };

  /// Binds every option of `o` to `schema` (the fields' current values are the defaults).
  PolicyOptions(TrainOptions& o, ConfigSchema& schema) : o_(o), schema_(schema) { declare(); }
  PolicyOptions(const PolicyOptions&) = delete;
  PolicyOptions& operator=(const PolicyOptions&) = delete;

  /// The flags, bound to the same fields as the schema: parse, load the configuration, parse
  /// again, then finish() (gap::trainer::app::load_then_flags).
  void add_flags(CLI::App& app) {
    for (auto& opt : options_) {
      CLI::Option* o = opt.add_flag(app, opt.flag_help());
      if (opt.required) o->required();
    }
  }
  /// Writes the spelled options back into the enums of TrainOptions. @throws ConfigError
  void finish() {
    for (auto& f : finish_) f();
  }
  /// gap-train-policy's arguments for the current values: every configurable option, then
  /// the command-line-only options that differ from their defaults, in declaration order.
  std::vector<std::string> command() const {
    std::vector<std::string> out;
    for (const bool configurable : {true, false}) {
      for (const auto& opt : options_) {
        if (opt.key.empty() == configurable) continue;
        const std::string v = opt.text();
        if (!configurable && v == opt.default_text) continue;
        out.push_back(opt.flag);
        if (opt.kind != Option::Kind::kSwitch) out.push_back(v);
      }
    }
    return out;
  }
  const std::deque<Option>& options() const noexcept { return options_; }

 private:
  static constexpr int64_t kMaxSeed = std::numeric_limits<int64_t>::max();

  /// The one declaration of each option. "policy." keys are [policy] in train.toml.
  void declare() {
    TrainOptions& o = o_;
    ModelConfig& m = o.model;
    text("", "--data", &o.data, "dataset directory (gap-train dataset)", true);
    text("", "--out", &o.out, "checkpoint file (also OUT.jsonl, OUT.png)", true);
    spelled("policy.method", "--method", &m.method, kMethodSpellings, "training method");
    spelled("policy.fusion", "--fusion", &m.fusion, kFusionSpellings, "how the chunks' features are combined");
    choice("policy.preset", "--preset", &m.preset, {std::begin(kPresetNames), std::end(kPresetNames)}, "network size");
    num("policy.image_size", "--image-size", &o.image_size, 0, 512, "network input side [px], 0: the preset's (cpu-small 32, paper 96)");
    finish_.push_back([&o] {
      if (o.image_size > 0 && o.image_size < 8) throw ConfigError("command line", "policy.image_size", "must be 0 or at least 8");
    });
    num("policy.epochs", "--epochs", &o.epochs, 1, 1000000, "epochs");
    num("policy.batch", "--batch", &o.batch, 1, 1000000, "global batch size (split over ranks)");
    num("policy.lr", "--lr", &o.lr, 1e-8, 1.0, "Adam learning rate");
    num("policy.weight_decay", "--weight-decay", &o.weight_decay, 0.0, 1.0, "Adam weight decay");
    num("policy.seed", "--seed", &o.seed, uint64_t{0}, static_cast<uint64_t>(kMaxSeed), "seed (weights, shuffle, augmentation, mask)");
    choice("policy.device", "--device", &o.device, {}, "cpu | cuda[:N]");
    sw("", "--resume", &o.resume, true, "continue from OUT if it exists (bit-for-bit)");
    num("", "--world-size", &o.world_size, 1, 4096, "data-parallel ranks");
    num("", "--rank", &o.rank, 0, 4095, "this process's rank");
    text("", "--master", &o.master, "rendezvous ADDR:PORT (TCPStore, served by rank 0)");
    num("policy.threads", "--threads", &o.threads, 0, 1024, "intra-op threads, 0: cores / local ranks");
    num("policy.loader_threads", "--loader-threads", &o.loader_threads, 0, 64, "background batch workers");
    num("policy.augment_shift", "--augment-shift", &o.augment_shift, -1, 64,
        "random shift [px] of the network input, 0: off, -1: 4 px per 96 px of input");
    spelled("policy.action_frame", "--action-frame", &m.action_frame, kActionFrameSpellings,
            "action targets: relative position, relative pose, or absolute");
    num("policy.mask_prob", "--mask-prob", &m.mask_prob, 0.0, 1.0, "method mask: drop probability");
    num("policy.aux_weight", "--aux-weight", &m.aux_weight, 0.0, 1000.0, "method aux: weight of the auxiliary loss");
    num("policy.max_steps_per_epoch", "--max-steps-per-epoch", &o.max_steps_per_epoch, 0, 1000000000, "cap on steps per epoch, 0: all");
    num("policy.gap.lambda", "--gap-lambda", &o.gap.lambda, 0.0, 10.0, "GAP lambda");
    num("policy.gap.fraction", "--gap-fraction", &o.gap.active_fraction, 0.0, 1.0, "fraction of training with GAP active");
    spelled("policy.gap.formula", "--gap-formula", &o.gap.formula, kGapFormulaSpellings,
            "eq5: lambda (1 - rho) | linear: 1 - lambda rho");
    spelled("policy.gap.apply", "--gap-apply", &o.gap.apply, kGapApplySpellings, "where the GAP coefficient acts");
    spelled("policy.gap.reduce", "--gap-reduce", &o.gap.reduce, kGapReduceSpellings, "per-sample coefficients or their batch mean");
    spelled("policy.gap.rho", "--gap-rho", &o.gap.rho, kGapRhoSpellings,
            "source of rho: the dataset's (gap-train phases) | expert phase changes | a constant");
    num("policy.gap.rho_value", "--gap-rho-value", &o.gap.rho_value, 0.0, 1.0, "rho of every sample for --gap-rho constant");
    num("policy.gap.expert_window", "--gap-expert-window", &o.gap.expert_window, 0, 1000,
        "--gap-rho expert: rho 1 within this many ticks of a change of expert phase");
    choice("policy.diag_rho", "--diag-rho", &o.diag_rho, {"auto", "dataset", "expert"},
           "which samples the diagnostics count as transitions (auto: the dataset's rho, else expert phase changes)");
    num("", "--stop-after", &o.stop_after_epochs, 0, 1000000, "stop after this many epochs (checkpoint kept; --resume continues)");
    text("", "--phase-model", &o.phase_model, "phase model file to store in the checkpoint");
    sw("", "--no-progress", &o.progress, false, "no progress bar");
  }

  Option& add(const std::string& key, const std::string& flag, const std::string& help, Option::Kind kind) {
    Option& opt = options_.emplace_back();
    opt.key = key;
    opt.flag = flag;
    opt.help = help;
    opt.kind = kind;
    return opt;
  }
  // The bound storage: a field itself, or a spelling / int64 the schema and CLI11 write.
  template <typename T>
  T* slot(T init) {
    if constexpr (std::is_same_v<T, std::string>) return &strings_.emplace_back(std::move(init));
    else return &ints_.emplace_back(init);
  }

  /// An integer or number in [min, max].
  template <typename T>
  void num(const std::string& key, const std::string& flag, T* field, T min, T max, const std::string& help) {
    constexpr bool kFloat = std::is_floating_point_v<T>;
    Option& opt = add(key, flag, help, kFloat ? Option::Kind::kDouble : Option::Kind::kInt);
    opt.min = static_cast<double>(min);
    opt.max = static_cast<double>(max);
    if constexpr (kFloat || std::is_same_v<T, int>) {
      if (!key.empty()) schema_.add(key, field, min, max, opt.key_help());
      opt.text = [field] { return kFloat ? shortest_text(static_cast<double>(*field)) : std::to_string(*field); };
      opt.add_flag = [field, flag, key, min, max](CLI::App& app, const std::string& h) {
        return app.add_option(flag, *field, h)->check(naming(CLI::Range(min, max), key))->capture_default_str();
      };
    } else {  // wider integers (uint64_t seed) through an int64_t the schema can bind
      int64_t* v = slot<int64_t>(static_cast<int64_t>(*field));
      if (!key.empty()) schema_.add(key, v, static_cast<int64_t>(min), static_cast<int64_t>(max), opt.key_help());
      opt.text = [v] { return std::to_string(*v); };
      opt.add_flag = [v, flag, key, min, max](CLI::App& app, const std::string& h) {
        return app.add_option(flag, *v, h)
            ->check(naming(CLI::Range(static_cast<int64_t>(min), static_cast<int64_t>(max)), key))
            ->capture_default_str();
      };
      finish_.push_back([v, field] { *field = static_cast<T>(*v); });
    }
    opt.default_text = opt.text();
  }
  /// A string, one of `choices` (empty: any).
  void choice(const std::string& key, const std::string& flag, std::string* field, std::vector<std::string> choices,
              const std::string& help) {
    Option& opt = add(key, flag, help + (choices.empty() ? "" : ": " + join(choices)), Option::Kind::kString);
    opt.choices = std::move(choices);
    if (!key.empty()) schema_.add(key, field, opt.choices, opt.key_help());
    opt.text = [field] { return *field; };
    opt.add_flag = [field, flag, key, choices = opt.choices](CLI::App& app, const std::string& h) {
      CLI::Option* o = app.add_option(flag, *field, h)->capture_default_str();
      if (!choices.empty()) o->check(naming(CLI::IsMember(choices), key));
      return o;
    };
    opt.default_text = opt.text();
  }
  /// A command-line-only string.
  void text(const std::string& key, const std::string& flag, std::string* field, const std::string& help,
            bool required = false) {
    choice(key, flag, field, {}, help);
    options_.back().required = required;
  }
  /// An enum by its spellings (config.hpp's tables).
  template <typename E, size_t N>
  void spelled(const std::string& key, const std::string& flag, E* field, const Spelling<E> (&table)[N],
               const std::string& help) {
    std::vector<std::string> names;
    std::string current;
    for (const auto& s : table) {
      names.emplace_back(s.name);
      if (s.value == *field) current = s.name;
    }
    std::string* v = slot<std::string>(current);
    choice(key, flag, v, names, help);
    finish_.push_back([v, field, &table, key] {
      for (const auto& s : table)
        if (*v == s.name) {
          *field = s.value;
          return;
        }
      throw ConfigError("command line", key, "unknown value '" + *v + "'");
    });
  }
  /// A flag without a value that sets `*field = when_given` (command line only).
  void sw(const std::string& key, const std::string& flag, bool* field, bool when_given, const std::string& help) {
    Option& opt = add(key, flag, help, Option::Kind::kSwitch);
    opt.text = [field, when_given] { return *field == when_given ? "1" : ""; };
    opt.add_flag = [field, flag, when_given](CLI::App& app, const std::string& h) {
      return app.add_flag_callback(flag, [field, when_given] { *field = when_given; }, h);
    };
    opt.default_text = opt.text();
  }

  /// `v`, its message naming the config key as well as the flag.
  static CLI::Validator naming(const CLI::Validator& v, const std::string& key) {
    if (key.empty()) return v;
    return CLI::Validator(
        [v, key](std::string& s) {
          const std::string e = v(s);
          return e.empty() ? e : e + " (config key " + key + ")";
        },
        v.get_description());
  }

  static std::string join(const std::vector<std::string>& items) {
    std::string out;
    for (const auto& s : items) out += (out.empty() ? "" : " | ") + s;
    return out;
  }

  TrainOptions& o_;
  ConfigSchema& schema_;
  std::deque<Option> options_;
  std::deque<std::string> strings_;  // spellings of enums (deque: stable addresses)
  std::deque<int64_t> ints_;         // uint64_t fields as int64_t
  std::vector<std::function<void()>> finish_;
};

}  // namespace gap::trainer_policy
