#pragma once
/// @file plan.hpp
/// A grid as a list of independent cells with dependencies, and each cell's command lines.
/// Order: every data cell, then every train cell, then every eval cell, then every analysis
/// cell, so that one stage is one contiguous index range (one Slurm array per stage).

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "gap/study/grid.hpp"

namespace gap::study {

enum class Stage { kData, kTrain, kEval, kAnalysis };
const char* stage_name(Stage s) noexcept;

struct Cell {
  size_t index = 0;
  Stage stage = Stage::kData;
  std::string id;              ///< its directory under the study: data/T, train/T/M/seedS, eval/T/M/seedS/SETTING
  std::string task;
  std::string method;          ///< MethodSpec::name (train, eval)
  int64_t train_seed = -1;     ///< train, eval
  std::string setting;         ///< EvalSetting::name (eval)
  std::string analysis;        ///< "reliance" | "probe" (analysis: analysis/T/M/seedS/KIND)
  std::vector<size_t> deps;    ///< indices of the cells whose outputs it reads
};

/// One child process of a cell: `name` also names its log (DIR/<name>.log).
struct Command {
  std::string name;
  std::vector<std::string> argv;
};

/// The cells of `grid`, in stage order, each index equal to its position.
std::vector<Cell> plan_cells(const Grid& grid);

/// The command lines of `cell` with the study in `out_dir` (absolute) and the executables
/// in `bin_dir`.
std::vector<Command> cell_commands(const Grid& grid, const Cell& cell, const std::string& out_dir,
                                   const std::string& bin_dir);

/// The cell's commands with `out_dir` written "$OUT" and `bin_dir` "$BIN": what done.json
/// records and compares, so a moved study or another build directory is still the same cell.
std::vector<std::vector<std::string>> cell_signature(const std::vector<Command>& commands,
                                                     const std::string& out_dir, const std::string& bin_dir);

/// Where the cell's outputs go: out_dir/cell.id.
std::string cell_dir(const std::string& out_dir, const Cell& cell);
/// What the cell leaves behind besides its logs (checked after its commands succeeded):
/// data: dataset/phase_model.bin, train: policy.ckpt, eval: results.json, analysis:
/// reliance.json | probe.json (relative to cell_dir).
std::string cell_product(const Cell& cell);

/// In which order a runner starts the cells that are ready.
enum class RunOrder {
  kPlan,  ///< plan order: every training before the first evaluation (each stage as soon as it can)
  kSeed,  ///< training seed by training seed: every method's seed 0 trained, evaluated and analysed
          ///< before any seed 1 starts, so a study cut short has whole seeds of every method
};
/// RunOrder from "plan" | "seed"; @throws gap::ConfigError otherwise.
RunOrder parse_run_order(const std::string& name);

/// The cell indices in the order a runner considers them: `cells` in plan order, or stably
/// sorted by training seed (data cells, which have none, first).
std::vector<size_t> run_order(const std::vector<Cell>& cells, RunOrder order);

/// The first cell with this id; -1 if none.
long find_cell(const std::vector<Cell>& cells, const std::string& id);

}  // namespace gap::study
