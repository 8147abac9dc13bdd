#pragma once
// Internal header (includes torch): batched products of many tiny matrices, the attention of
// the policy's temporal transformers (sequences of 5-10 tokens, head width 16-32).

#include <torch/torch.h>

namespace gap::trainer_policy {

/// a [N][m][k] x b [N][k][n] -> [N][m][n], differentiable in both. Equal to torch::bmm up to
/// rounding. For the attention's shapes (m, n <= 10, k <= 32, N = batch x heads = 64-256)
/// ATen's CPU bmm calls the BLAS once per matrix through three select() views each, and the
/// per-call overhead is most of its time; this is one pass over the batch in a loop the
/// compiler vectorises, split over the intra-op threads (gap-bench train reports both).
torch::Tensor small_bmm(const torch::Tensor& a, const torch::Tensor& b);

/// Whether small_bmm handles these operands (CPU, float or double, 3-D, every matrix
/// dimension <= 64); others should go to torch::bmm.
bool small_bmm_applies(const torch::Tensor& a, const torch::Tensor& b);

}  // namespace gap::trainer_policy
