#pragma once
/// @file eval_report.hpp
/// Results of gap-eval: one record per rollout, results.json, and the paper-style table
/// (success rate in %, mean +- std over seeds, one row per policy, one column per task).

#include <cstdint>
#include <string>
#include <vector>

#include "gap/common/episode.hpp"

namespace gap::inference {

/// One rollout: the episode record that collection uses too (gap/common/episode.hpp), with
/// `policy` the policy's label (checkpoint stem or "expert") and `seed` the evaluation seed.
using RolloutResult = gap::EpisodeResult;

/// Success of one policy on one task (and placement / perturbation) over seeds.
struct SuccessCell {
  double mean_percent = 0.0;  ///< mean over seeds of each seed's success rate
  double std_percent = 0.0;   ///< sample standard deviation over seeds (0 for one seed)
  int seeds = 0;
  int rollouts = 0;
};

/// Cell for (policy, task, placement, perturbation); seeds = 0 where there is no rollout.
SuccessCell success_cell(const std::vector<RolloutResult>& results, const std::string& policy,
                         const std::string& task, const std::string& placement,
                         const std::string& perturbation);

/// Markdown table: rows = policies, columns = "task (placement[, perturbation])", cells
/// "mean ± std", in the order of first appearance.
std::string markdown_table(const std::vector<RolloutResult>& results, const std::string& title);

/// Writes {"rollouts": [...], "summary": [...]} to `path`. @throws std::runtime_error on I/O errors.
void write_results_json(const std::string& path, const std::vector<RolloutResult>& results);
/// Reads what write_results_json wrote. @throws std::runtime_error
std::vector<RolloutResult> read_results_json(const std::string& path);

}  // namespace gap::inference
