#pragma once
/// @file runner.hpp
/// Running cells: each in its own directory under the study, marked finished by done.json
/// (written by rename, after its commands succeeded and its product exists). A finished cell
/// is never run again; a directory without done.json is a partial cell: removed and redone.

#include <cstddef>
#include <string>
#include <vector>

#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"

namespace gap::study {

struct RunOptions {
  std::string out_dir;   ///< the study directory (made absolute by the caller)
  std::string bin_dir;   ///< the gap-* executables
  int jobs = 1;          ///< cells at once (run_study)
  bool keep_going = false;  ///< run_study: after a failure, still run the cells that do not depend on it
  bool quiet = false;    ///< no progress lines on stdout
  RunOrder order = RunOrder::kPlan;  ///< run_study: which ready cell starts first
};

enum class CellResult { kRan, kAlreadyDone, kFailed };

struct CellOutcome {
  CellResult result = CellResult::kFailed;
  std::string message;  ///< one line: what happened (the log to read on failure)
  double wall_s = 0.0;
};

/// The directory of the gap-* executables: `grid_bin` if set (relative: to the grid file),
/// else the directory of the running executable.
std::string resolve_bin_dir(const Grid& grid, const std::string& override_dir);

/// Copies the grid to out_dir/grid.toml (what gather, and the Slurm scripts, read) and writes
/// out_dir/plan.json. Creates out_dir.
void write_plan(const Grid& grid, const std::vector<Cell>& cells, const RunOptions& options);

/// Runs one cell (its dependencies must be finished). Holds an exclusive lock on
/// out_dir/.locks/<id> while it runs, so two runners never run the same cell.
/// @throws gap::ConfigError when out_dir holds this cell finished with other commands
/// (a changed grid: use another --out or remove the cell).
CellOutcome run_cell(const Grid& grid, const std::vector<Cell>& cells, size_t index, const RunOptions& options);

/// Runs every cell not yet finished, `jobs` at once, in dependency order; then gathers.
/// @return 0 if every cell finished, 1 otherwise.
int run_study(const Grid& grid, const RunOptions& options);

/// True if out_dir/<cell.id>/done.json exists.
bool cell_done(const std::string& out_dir, const Cell& cell);

}  // namespace gap::study
