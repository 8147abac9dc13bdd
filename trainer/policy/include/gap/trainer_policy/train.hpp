#pragma once
/// @file train.hpp
/// `gap-train policy`: behaviour cloning of the vision-proprioception policy with the
/// paper's baselines and GAP (docs/policy.md). Torch-free interface; libtorch is used
/// inside gap::trainer_policy only.

#include <cstdint>
#include <string>
#include <vector>

#include "gap/trainer_policy/config.hpp"

namespace gap::trainer_policy {

/// Diagnostics of one epoch (one line of OUT.jsonl).
struct EpochRecord {
  int epoch = 0;              ///< 0-based
  int64_t step = 0;           ///< global optimisation steps done after this epoch
  double train_loss = 0.0;    ///< mean BC loss of the epoch's steps (rank 0's shard)
  double aux_loss = 0.0;      ///< mean auxiliary loss (method aux)
  double val_loss = -1.0;     ///< BC loss on the validation episodes (-1: none)
  double gap_fraction = 0.0;  ///< fraction of the epoch's steps with GAP active
  double lr_proprio = 0.0;    ///< mean learning rate of the proprioception group
  /// Gradient norms of the BC loss, per modality chunk, over samples with rho > 0.5
  /// ("hi", transitions) and rho <= 0.5 ("lo"); -1 where a group is empty or absent.
  double grad_vision_hi = -1.0, grad_vision_lo = -1.0;
  double grad_proprio_hi = -1.0, grad_proprio_lo = -1.0;
  int64_t n_hi = 0, n_lo = 0;  ///< samples in each group
  double seconds = 0.0;        ///< wall time of the epoch's training steps
  double cpu_seconds = 0.0;    ///< process CPU time (all threads, loader included) over those steps
  double samples_per_s = 0.0;  ///< global samples per second
};

/// Result of a run.
struct TrainSummary {
  int epochs_done = 0;
  int64_t steps = 0;
  double seconds = 0.0;        ///< wall time of this invocation
  double samples_per_s = 0.0;  ///< mean training throughput of this invocation
  std::vector<EpochRecord> records;  ///< all epochs, including those before a resume
};

/// Trains (or, with `o.resume` and an existing checkpoint at `o.out`, continues) a policy.
/// Writes the checkpoint `o.out` after every epoch (atomically), `o.out`.jsonl and
/// `o.out`.png. With world_size > 1 every rank calls this; rank 0 writes the files.
/// @throws std::runtime_error (bad dataset, options, I/O, rendezvous failure).
TrainSummary train_policy(const TrainOptions& o);

/// One record as a JSON object (text, one line).
std::string to_json(const EpochRecord& r);

/// Draws the loss curves (train, validation) and the per-phase gradient norms into one PNG.
/// @throws std::runtime_error if the file cannot be written.
void write_curves_png(const std::vector<EpochRecord>& records, const std::string& path);

}  // namespace gap::trainer_policy
