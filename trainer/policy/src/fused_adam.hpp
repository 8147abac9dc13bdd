#pragma once
// Internal header (includes torch): torch::optim::Adam's update in one pass per parameter.

#include <torch/torch.h>

namespace gap::trainer_policy {

/// One Adam step of `opt`, with its own options, state and state keys (so checkpoints and
/// resumes are unchanged), computed in one loop over each parameter's elements instead of
/// libtorch 1.13's ten tensor operations per parameter, several of them on scalar tensors
/// (~60 us per parameter: ~8 ms of a 70 ms cpu-small step for its 124 parameters). Falls
/// back to opt.step() where it does not apply (amsgrad; a non-float, non-contiguous or
/// non-CPU parameter or gradient). Same result as opt.step() up to rounding.
void adam_step(torch::optim::Adam& opt);

/// Process-wide: false sends adam_step to opt.step() (gap-bench train's ATen-only side).
void set_fused_adam(bool on);
bool fused_adam_enabled();

}  // namespace gap::trainer_policy
