#pragma once
/// @file probe.hpp
/// Linear probing of a trained policy's frozen visual branch (`gap-eval probe`, the paper's
/// appendix "Linear-Probing Experiments on the Visual Features"): the policy is loaded and
/// frozen, its vision chunk's output z_v (what enters the fusion) is extracted for every
/// sample of the dataset, and a separate head is trained on z_v alone to predict the
/// (normalised) action chunk on the train split; its MSE on the val split measures how much
/// the visual features say about the action. The same probe on the proprioception chunk's
/// output z_s and a predict-the-mean baseline give the scale. Torch-free header; the
/// implementation lives in gap::inference_torch.

#include <cstdint>
#include <string>
#include <vector>

namespace gap::inference {

struct ProbeOptions {
  std::string policy;          ///< checkpoint (gap-train policy)
  std::string data;            ///< dataset (docs/dataset-format.md): train split trains, val split evaluates
  std::string head = "linear"; ///< "linear" (d -> L x 8) | "mlp" (the policy head's 3-layer shape)
  int epochs = 100;
  int batch = 256;
  double lr = 1e-3;            ///< Adam
  double weight_decay = 0.0;
  uint64_t seed = 0;
  bool proprio = true;         ///< also probe z_s (vision-proprioception policies)
  int threads = 2;             ///< torch intra-op threads
  std::string device = "cpu";  ///< for the frozen policy's feature extraction
  int feature_batch = 64;      ///< batch of the feature extraction
  /// Optional second dataset (e.g. out-of-distribution demonstrations) on all of whose
  /// samples the trained probes, the baseline and the policy are evaluated too.
  std::string eval_data;
};

/// Mean squared error over all L x 8 normalised dimensions, and split by kind.
struct ProbeMse {
  double all = 0.0;
  double position = 0.0;     ///< the 3 position dimensions of every step
  double orientation = 0.0;  ///< the 4 quaternion dimensions
  double gripper = 0.0;
};

/// One probe: a head trained on one kind of features.
struct ProbeRun {
  std::string features;               ///< "vision" | "proprio"
  int dim = 0;                        ///< feature width
  std::vector<double> train_loss;     ///< per epoch: mean training loss (MSE) over its batches
  std::vector<double> val_mse;        ///< per epoch: MSE on the val split after the epoch
  ProbeMse train;                     ///< after training, on the whole train split
  ProbeMse val;                       ///< after training, on the val split
  double val_r2 = 0.0;                ///< 1 - val.all / baseline val MSE
  ProbeMse eval;                      ///< on options.eval_data (if given)
};

struct ProbeResult {
  ProbeOptions options;
  std::string policy_method;           ///< vision | concat | gap | mask | aux
  std::string policy_fusion;
  std::string preset;
  int64_t train_samples = 0;
  int64_t val_samples = 0;
  int target_dim = 0;                  ///< L x 8
  ProbeMse baseline_val;               ///< predicting the train split's mean target
  ProbeMse policy_val;                 ///< the full policy's own prediction (vision + proprioception)
  int64_t eval_samples = 0;            ///< samples of options.eval_data (0: none given)
  ProbeMse baseline_eval, policy_eval; ///< the same on options.eval_data
  std::vector<ProbeRun> runs;          ///< vision first, then proprio (if probed)
  uint64_t weights_digest_before = 0;  ///< the policy's weights before and after probing
  uint64_t weights_digest_after = 0;
  double extract_s = 0.0;              ///< wall seconds for the feature extraction
  double train_s = 0.0;                ///< wall seconds for training the probes
};

/// Runs the probe. `log` (may be null) receives one progress line per epoch and probe.
/// @throws std::runtime_error (unreadable checkpoint or dataset, mismatching dataset, a
///         split without samples), std::invalid_argument (bad options).
ProbeResult run_probe(const ProbeOptions& options, void (*log)(const char* line) = nullptr);

/// probe.json contents. Keys: policy, data, head, epochs, batch, lr, weight_decay, seed,
/// policy_method, policy_fusion, preset, train_samples, val_samples, target_dim,
/// baseline_val_mse {all, position, orientation, gripper}, policy_val_mse {...},
/// probes [{features, dim, train_loss [], val_mse_curve [], train_mse {...}, val_mse {...},
/// val_r2}], with eval_data also eval_data, eval_samples, baseline_eval_mse,
/// policy_eval_mse and per probe eval_mse; frozen (digests equal), weights_digest_before/after (hex), extract_s, train_s.
std::string probe_json(const ProbeResult& result);
/// A short Markdown table: one row per probe plus the baseline and the full policy.
std::string probe_table(const ProbeResult& result);

}  // namespace gap::inference
