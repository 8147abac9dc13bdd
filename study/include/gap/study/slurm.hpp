#pragma once
/// @file slurm.hpp
/// Slurm job arrays for a study: one array per stage (its cells are one contiguous index
/// range of the plan), each stage after the previous with --dependency=afterok, then a
/// gather job. Every array task runs `gap-study cell ... --index FIRST+SLURM_ARRAY_TASK_ID`
/// against the shared study directory; a finished cell exits 0 at once, so resubmitting
/// continues a study.

#include <string>
#include <vector>

#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"
#include "gap/study/runner.hpp"

namespace gap::study {

struct SbatchOptions {
  std::string gap_study;      ///< the gap-study executable the tasks run (absolute)
  std::string partition;      ///< --partition; "": the cluster's default
  std::string time;           ///< --time per array task; "": the partition's default
  std::string account;        ///< --account; "": none
  int cpus_per_task = 2;      ///< --cpus-per-task
  int max_parallel = 0;       ///< --array=...%N: at most N tasks of an array at once; 0: no limit
  std::vector<std::string> extra;  ///< more "#SBATCH" options, verbatim (e.g. "--mem=8G")
};

struct SbatchFiles {
  std::vector<std::string> scripts;  ///< data, train, eval[, analysis], gather .sbatch
  std::string submit;                ///< submit.sh: sbatch of each with the dependencies
};

/// Writes out_dir/slurm/{data,train,eval,gather}.sbatch (analysis.sbatch too when the grid has
/// analysis cells: after train, beside eval) and submit.sh (and out_dir/grid.toml, plan.json
/// through write_plan).
SbatchFiles write_sbatch(const Grid& grid, const std::vector<Cell>& cells, const RunOptions& run,
                         const SbatchOptions& options);

/// Single-quoted for bash.
std::string shell_quote(const std::string& s);

}  // namespace gap::study
