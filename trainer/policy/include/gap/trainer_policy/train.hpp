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
  /// ("hi", transitions) and rho <= 0.5 ("lo"); -1 where a group is empty or absent. The
  /// split uses the reference rho: the dataset's rho.f32 when it has phase labels (whatever
  /// --gap-rho says, so that variants compare on the same samples), else the expert
  /// indicator (expert_transition_rho), else none (every sample "lo").
  double grad_vision_hi = -1.0, grad_vision_lo = -1.0;
  double grad_proprio_hi = -1.0, grad_proprio_lo = -1.0;
  int64_t n_hi = 0, n_lo = 0;  ///< samples in each group
  /// The part of the next Adam step each group's gradient makes, on the same samples and
  /// split as the gradient norms (docs/policy.md, "What each variant changes under Adam"):
  /// || step(g) - step(0) || over the chunk's parameters, g the gradient of the group's mean BC
  /// loss as training adjusts it (GAP's hook, on or off as at the epoch's last step), step(g)
  /// Adam's own update from the current optimiser state (moments, bias corrections, the
  /// group's learning rate for that batch, GAP's lr scaling included), step(0) the same with a
  /// zero gradient (momentum alone); -1 where absent.
  double adam_vision_hi = -1.0, adam_vision_lo = -1.0;
  double adam_proprio_hi = -1.0, adam_proprio_lo = -1.0;
  /// The actual Adam step ||theta_after - theta_before|| of each chunk's parameters, mean over
  /// the epoch's steps, and over the steps whose global batch holds more ("hi") or not more
  /// ("lo") transition samples (reference rho > 0.5) than the training set; -1 where absent.
  double step_vision = -1.0, step_proprio = -1.0;
  double step_vision_hi = -1.0, step_vision_lo = -1.0;
  double step_proprio_hi = -1.0, step_proprio_lo = -1.0;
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

/// Draws the loss curves (train, validation), the per-phase gradient norms and the per-phase
/// parts of the Adam step (EpochRecord::adam_*) into one PNG.
/// @throws std::runtime_error if the file cannot be written.
void write_curves_png(const std::vector<EpochRecord>& records, const std::string& path);

}  // namespace gap::trainer_policy
