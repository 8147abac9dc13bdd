#pragma once
// Internal header (includes torch): one optimisation step with GAP, checkpoints and the
// data-parallel collective. Used by trainer.cpp, the tests and the benchmark.

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "gap/trainer_policy/loader.hpp"
#include "gap/trainer_policy/train.hpp"
#include "model.hpp"

namespace gap::trainer_policy {

/// A batch on the training device.
struct TorchBatch {
  torch::Tensor images, state, action, rho, keep;
  torch::Tensor ref_rho;  ///< [B] diagnostics' split (> 0.5: transition); undefined: rho
  double global_rho_mean = 0.0;
  double global_ref_hi = 0.0;  ///< fraction of the global batch with ref_rho > 0.5
  int64_t size = 0;
};
/// Copies a host batch to `dev` (uint8 images stay uint8).
TorchBatch to_torch(const HostBatch& b, const torch::Device& dev);

/// GAP's per-sample coefficients [B] (reduce = batch: the global batch mean broadcast).
torch::Tensor gap_coefficients(const TorchBatch& b, const GapOptions& g);

/// Gradient averaging over data-parallel ranks.
class Collective {
 public:
  virtual ~Collective() = default;
  /// Replaces each tensor by its mean over the ranks.
  virtual void allreduce_mean(std::vector<torch::Tensor>& tensors) = 0;
  /// Copies rank 0's values into every rank's tensors.
  virtual void broadcast(std::vector<torch::Tensor>& tensors) = 0;
  virtual void barrier() = 0;
};
/// ProcessGroupGloo (or NCCL on CUDA where libtorch has it) over a TCPStore at `master`
/// (ADDR:PORT; rank 0 serves it). @throws std::runtime_error.
std::unique_ptr<Collective> make_collective(int world_size, int rank, const std::string& master,
                                            const torch::Device& dev);

/// Loss pieces of one step.
struct StepLoss {
  double total = 0.0, bc = 0.0, aux = 0.0;
  double lr_proprio = 0.0;
  /// ||theta_after - theta_before|| of each chunk's parameters over this step's Adam update
  /// (PolicyTrainer::set_measure_steps; -1 when not measured or the chunk is absent).
  double step_vision = -1.0, step_proprio = -1.0;
};

/// Per-phase gradient norms and Adam-preconditioned updates (see EpochRecord).
struct PhaseNorms {
  double vision_hi = -1, vision_lo = -1, proprio_hi = -1, proprio_lo = -1;
  /// || step(g) - step(0) || of each group's mean-loss gradient over each chunk (EpochRecord::adam_*).
  double adam_vision_hi = -1, adam_vision_lo = -1, adam_proprio_hi = -1, adam_proprio_lo = -1;
  int64_t n_hi = 0, n_lo = 0;
};

/// The network with its Adam optimiser: parameter group 0 = vision chunk + head,
/// group 1 = proprioception chunk (absent for method vision).
class PolicyTrainer {
 public:
  PolicyTrainer(const ModelConfig& cfg, double lr, double weight_decay, const GapOptions& gap,
                const torch::Device& dev);
  /// Zeroes the gradients, runs forward and backward (GAP hook when `gap_on` and the
  /// method is gap with application grad/both); leaves the gradients in the parameters.
  StepLoss forward_backward(const TorchBatch& b, bool gap_on);
  /// forward_backward, gradient averaging over `coll` (if any), the proprioception
  /// group's learning rate (GAP application lr/both), and one Adam step.
  StepLoss step(const TorchBatch& b, bool gap_on, Collective* coll);
  /// BC loss without gradients, in eval mode.
  double eval_loss(const TorchBatch& b);
  /// Gradient norms of the unadjusted BC loss per chunk and phase group (ref_rho > 0.5 or
  /// not), and the part of the next Adam step each group's gradient would make: g the gradient
  /// of the group's mean loss as training adjusts it (GAP's hook when `gap_on` and apply
  /// grad/both), step(g) Adam's update from the current optimiser state with that gradient at
  /// the parameter group's learning rate (x GAP's batch coefficient when `gap_on` and apply
  /// lr/both), step(0) the same with a zero gradient (momentum alone). In eval mode; changes
  /// neither the parameters nor the optimiser state.
  PhaseNorms phase_norms(const TorchBatch& b, bool gap_on = false);
  /// Whether step() measures each chunk's update norm (StepLoss::step_*; a copy of the
  /// parameters per step). Off by default.
  void set_measure_steps(bool on) { measure_steps_ = on; }
  /// The proprioception group's learning rate step() uses for `b` (GAP's lr scaling).
  double proprio_lr(const TorchBatch& b, bool gap_on) const;

  PolicyNet& net() noexcept { return net_; }
  torch::optim::Adam& optimizer() noexcept { return *opt_; }
  const ModelConfig& config() const noexcept { return cfg_; }
  bool has_proprio_group() const noexcept { return proprio_group_ >= 0; }

  /// Writes a checkpoint: weights, config, optimiser, RNG, `state_json`, phases (atomic).
  void save(const std::string& path, const std::string& train_json, const std::string& state_json,
            const std::string& phases_json, const std::string& phase_model) const;
  /// Restores weights, optimiser and RNG from a checkpoint of the same configuration;
  /// returns its state JSON.
  std::string load_training_state(const std::string& path);

 private:
  ModelConfig cfg_;
  double lr_;
  GapOptions gap_;
  torch::Device dev_;
  PolicyNet net_{nullptr};
  std::unique_ptr<torch::optim::Adam> opt_;
  int proprio_group_ = -1;
  bool measure_steps_ = false;
  std::vector<torch::Tensor> before_vision_, before_proprio_;  // step(): parameters before the update
};

/// Reads the config JSON of a checkpoint (no network is built).
std::string read_checkpoint_config(const std::string& path);

}  // namespace gap::trainer_policy
