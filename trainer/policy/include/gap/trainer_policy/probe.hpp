#pragma once
/// @file probe.hpp
/// Linear probing of a trained policy's visual features z_v (`gap-train-probe`,
/// docs/policy.md "Linear probe"): the vision chunk is frozen, z_v is computed for every sample
/// of the dataset's fit split (train) and evaluation split (val), and a ridge regression from
/// z_v to each target is fitted on the one and scored (R^2) on the other. Targets: the tool
/// position (state p_t), the task object's position (SIM_TASK object 0, read from the
/// episodes' source logs), the expert phase (one-hot; R^2 and argmax accuracy). Torch-free
/// interface; the features are computed inside gap::trainer_policy.

#include <cstdint>
#include <string>
#include <vector>

namespace gap::trainer_policy {

/// A ridge regression y = W^T standardise(x) + b, fitted in closed form.
struct RidgeModel {
  int dim = 0, outputs = 0;
  std::vector<double> mean, scale;  ///< [dim] feature standardisation (over the fit set)
  std::vector<double> weights;      ///< [dim + 1][outputs] row-major; the last row is the intercept
};

/// Fits `y` [n][k] from `x` [n][d] (row-major): features standardised on this set (a constant
/// feature gets scale 1), then W = (Z^T Z / n + alpha I)^-1 Z^T (y - mean y) / n, the intercept
/// unpenalised (alpha is per sample and per unit feature variance).
/// @throws std::invalid_argument for sizes that do not match, n < 1 or alpha < 0.
RidgeModel fit_ridge(const std::vector<float>& x, const std::vector<double>& y, int64_t n, int d, int k, double alpha);
/// Predictions [n][k] of `m` for `x` [n][d].
std::vector<double> ridge_predict(const RidgeModel& m, const std::vector<float>& x, int64_t n);
/// Coefficient of determination per output: 1 - SS_res / SS_tot, SS_tot about the evaluation
/// set's own mean (0 for a constant prediction of that mean; negative when worse). An output
/// that is constant in the evaluation set gets NaN.
std::vector<double> r_squared(const std::vector<double>& y, const std::vector<double>& pred, int64_t n, int k);

/// What gap-train-probe does.
struct ProbeOptions {
  std::string policy;             ///< checkpoint (gap-train-policy's OUT)
  std::string data;               ///< dataset the policy can read (same cameras, chunk length)
  std::string fit_split = "train";
  std::string eval_split = "val";
  double ridge = 1e-3;            ///< alpha of fit_ridge
  std::string logs_dir;           ///< where the episodes' source logs are if not at their recorded path
  int threads = 0;                ///< intra-op threads (0: torch's default)
  int batch = 256;                ///< samples per forward pass
  int64_t max_samples = 0;        ///< per split, evenly spaced; 0: all
};

/// Runs the probe and returns one JSON object (text): the policy's method and fusion, the
/// feature size, the samples per split, and per target its R^2 per dimension and mean on the
/// evaluation split (and on the fit split), the phase's accuracy, or "skipped" with the reason.
/// @throws std::runtime_error (unreadable checkpoint or dataset, a dataset the policy cannot
/// read, an empty split).
std::string run_probe(const ProbeOptions& o);

}  // namespace gap::trainer_policy
