#pragma once
/// @file grid.hpp
/// A study's grid (docs/study.md): tasks x methods x training seeds x evaluation settings,
/// plus the options of each stage (collection, dataset, phases, training, evaluation) and of
/// the statistics. Read from TOML and checked completely before anything runs.

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace gap::study {

/// One training method of the grid: a name (directory, table row) and gap-train's --method.
struct MethodSpec {
  std::string name;               ///< unique, [a-z0-9_.-]
  std::string method;             ///< vision | concat | gap | mask | aux
  std::vector<std::string> args;  ///< extra gap-train policy flags (ablations: --gap-formula eq5)
};

/// One evaluation setting: where gap-eval places the objects and which visual perturbation.
struct EvalSetting {
  std::string name;          ///< unique, [a-z0-9_.-]
  std::string placement;     ///< id | ood
  std::string perturbation;  ///< "" | table-color | object-color | lighting
};

struct CollectOptions {
  int64_t episodes = 100;  ///< demonstrations per task (docs/policy.md: 100 for studies)
  int64_t seed = 1;        ///< seed of the first demonstration
  std::vector<std::string> args;
};

struct TrainOptions {
  int64_t epochs = 30;
  int64_t batch = 64;
  std::string preset = "cpu-small";
  int64_t threads = 0;  ///< --threads; 0: gap-train's default
  std::vector<std::string> args;
};

struct EvalOptions {
  int64_t rollouts = 50;         ///< gap-eval --episodes: rollouts per evaluation seed
  int64_t seeds = 1;             ///< gap-eval --seeds
  int64_t seed_base = 100000;    ///< gap-eval --seed-base (demonstrations use small seeds)
  std::vector<std::string> args;
};

/// Optional per-policy measurements of the mechanism (docs/RESULTS.md, "Modality reliance";
/// the paper's linear probing), offline on the task's dataset: one cell each per train cell.
struct AnalysisOptions {
  bool reliance = false;                ///< gap-eval reliance (camera swap, state perturbation)
  std::vector<std::string> reliance_args;
  bool probe = false;                   ///< gap-eval probe (linear probe of z_v and z_s)
  std::vector<std::string> probe_args;
};

struct StatsOptions {
  std::vector<std::pair<std::string, std::string>> comparisons;  ///< (a, b): a - b per task, setting
  int64_t bootstrap_samples = 10000;
  int64_t bootstrap_seed = 1;
};

struct Grid {
  std::string source;  ///< the file it was read from
  std::string name = "study";
  std::vector<std::string> tasks;
  std::vector<MethodSpec> methods;
  std::vector<int64_t> train_seeds;
  std::vector<EvalSetting> settings;
  CollectOptions collect;
  std::vector<std::string> dataset_args;  ///< extra gap-train dataset flags
  std::vector<std::string> phases_args;   ///< extra gap-train phases flags
  TrainOptions train;
  EvalOptions eval;
  AnalysisOptions analysis;
  StatsOptions stats;
  std::string bin_dir;  ///< where gap-collect, gap-train, gap-eval are; "": next to gap-study
};

/// Reads and checks a grid. Comparisons default to (gap, concat) and (gap, vision) for the
/// method names present.
/// @throws gap::ConfigError naming the file, the key and what is wrong (exit code 2).
Grid load_grid(const std::string& path);
/// The same from TOML text; `source` names it in errors.
Grid parse_grid(const std::string& toml_text, const std::string& source);

}  // namespace gap::study
