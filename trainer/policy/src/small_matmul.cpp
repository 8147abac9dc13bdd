// small_bmm (small_matmul.hpp): a forward kernel and an autograd function whose backward
// is the same kernel on transposed operands.
#include "small_matmul.hpp"

#include <ATen/Parallel.h>

namespace gap::trainer_policy {
namespace {

constexpr int64_t kMaxDim = 64;

// c[i][j] = sum_p a[i][p] b[p][j] for every matrix of the batch; all operands contiguous.
// The innermost loop runs along c's and b's rows, contiguous, so it vectorises.
template <class T>
void batched_product(const T* a, const T* b, T* c, int64_t N, int64_t m, int64_t k, int64_t n) {
  // Grain: enough matrices per task that the split pays (one matrix is ~m*k*n MACs).
  const int64_t grain = std::max<int64_t>(1, 16384 / std::max<int64_t>(1, m * k * n));
  at::parallel_for(0, N, grain, [&](int64_t begin, int64_t end) {
    for (int64_t z = begin; z < end; ++z) {
      const T* A = a + z * m * k;
      const T* B = b + z * k * n;
      T* Cz = c + z * m * n;
      for (int64_t i = 0; i < m; ++i) {
        T* row = Cz + i * n;
        for (int64_t j = 0; j < n; ++j) row[j] = T(0);
        for (int64_t p = 0; p < k; ++p) {
          const T s = A[i * k + p];
          const T* brow = B + p * n;
          for (int64_t j = 0; j < n; ++j) row[j] += s * brow[j];
        }
      }
    }
  });
}

torch::Tensor batched_product(const torch::Tensor& a0, const torch::Tensor& b0) {
  const torch::Tensor a = a0.contiguous(), b = b0.contiguous();
  const int64_t N = a.size(0), m = a.size(1), k = a.size(2), n = b.size(2);
  torch::Tensor c = torch::empty({N, m, n}, a.options());
  if (a.scalar_type() == torch::kDouble)
    batched_product(a.data_ptr<double>(), b.data_ptr<double>(), c.data_ptr<double>(), N, m, k, n);
  else
    batched_product(a.data_ptr<float>(), b.data_ptr<float>(), c.data_ptr<float>(), N, m, k, n);
  return c;
}

class SmallBmm : public torch::autograd::Function<SmallBmm> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& a, const torch::Tensor& b) {
    ctx->save_for_backward({a, b});
    return batched_product(a, b);
  }
  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& a = saved[0];
    const torch::Tensor& b = saved[1];
    const torch::Tensor& g = grads[0];
    torch::Tensor ga, gb;
    if (ctx->needs_input_grad(0)) ga = batched_product(g, b.transpose(1, 2));  // dL/da = g b^T
    if (ctx->needs_input_grad(1)) gb = batched_product(a.transpose(1, 2), g);  // dL/db = a^T g
    return {ga, gb};
  }
};

}  // namespace

bool small_bmm_applies(const torch::Tensor& a, const torch::Tensor& b) {
  if (a.dim() != 3 || b.dim() != 3 || !a.device().is_cpu() || !b.device().is_cpu()) return false;
  if (a.scalar_type() != b.scalar_type()) return false;
  if (a.scalar_type() != torch::kFloat && a.scalar_type() != torch::kDouble) return false;
  if (a.size(0) != b.size(0) || a.size(2) != b.size(1)) return false;
  return a.size(1) <= kMaxDim && a.size(2) <= kMaxDim && b.size(2) <= kMaxDim;
}

torch::Tensor small_bmm(const torch::Tensor& a, const torch::Tensor& b) {
  TORCH_CHECK(small_bmm_applies(a, b), "small_bmm: operands it does not handle");
  return SmallBmm::apply(a, b);
}

}  // namespace gap::trainer_policy
