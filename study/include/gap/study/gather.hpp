#pragma once
/// @file gather.hpp
/// A study's results from its directory: study.json (every cell), study.md (success mean +-
/// std over training seeds, pooled Wilson intervals, the paired differences with bootstrap
/// intervals and the rollouts needed to detect them, the mechanism cells' reliance and probe
/// values, the compute) and study.png (success per
/// method and setting with error bars). Reads only files: runs anywhere the directory is.

#include <string>

namespace gap::study {

struct GatherSummary {
  std::string study_json, table_md, plot_png;  ///< the files written
  std::string markdown;                        ///< study.md's text
  size_t cells = 0, cells_done = 0;
};

/// Reads out_dir/grid.toml and every finished cell; writes the three files into out_dir.
/// Unfinished cells are listed as such (gather works on a study in progress).
/// @throws gap::ConfigError for a bad grid.toml, std::runtime_error for unreadable results.
GatherSummary gather(const std::string& out_dir);

}  // namespace gap::study
