// adam_step (fused_adam.hpp).
#include "fused_adam.hpp"

#include <ATen/Parallel.h>
#include <c10/util/string_utils.h>

#include <atomic>
#include <cmath>
#include <stdexcept>

namespace gap::trainer_policy {
namespace {

std::atomic<bool> g_fused{true};

bool fusable(const torch::Tensor& t) {
  return t.defined() && t.device().is_cpu() && t.scalar_type() == torch::kFloat && t.is_contiguous();
}

// The arithmetic of libtorch's Adam::step, element by element:
//   g += wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;
//   p -= step_size m / (sqrt(v) / sqrt(bc2) + eps),  step_size = lr / bc1.
void update(float* p, const float* grad, float* m, float* v, int64_t n, float b1, float b2, float eps, float wd,
            float step_size, float bc2_sqrt) {
  at::parallel_for(0, n, 32768, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const float g = wd != 0.f ? grad[i] + wd * p[i] : grad[i];
      m[i] = m[i] * b1 + (1.f - b1) * g;
      v[i] = v[i] * b2 + (1.f - b2) * g * g;
      const float denom = std::sqrt(v[i]) / bc2_sqrt + eps;
      p[i] -= step_size * (m[i] / denom);
    }
  });
}

}  // namespace

void set_fused_adam(bool on) { g_fused.store(on); }
bool fused_adam_enabled() { return g_fused.load(); }

void adam_step(torch::optim::Adam& opt) {
  bool ok = g_fused.load(std::memory_order_relaxed);
  for (auto& group : opt.param_groups()) {
    ok = ok && !static_cast<const torch::optim::AdamOptions&>(group.options()).amsgrad();
    for (const auto& p : group.params()) ok = ok && (!p.grad().defined() || (fusable(p) && fusable(p.grad())));
  }
  if (!ok) {
    opt.step();
    return;
  }
  torch::NoGradGuard no_grad;
  for (auto& group : opt.param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamOptions&>(group.options());
    const double b1 = std::get<0>(o.betas()), b2 = std::get<1>(o.betas());
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      // The key libtorch's Adam (and its serialisation) uses for a parameter's state.
      auto& slot = opt.state()[c10::guts::to_string(p.unsafeGetTensorImpl())];
      if (!slot) {
        auto s = std::make_unique<torch::optim::AdamParamState>();
        s->step(0);
        s->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        s->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        slot = std::move(s);
      }
      auto& st = static_cast<torch::optim::AdamParamState&>(*slot);
      if (st.exp_avg().numel() != p.numel() || st.exp_avg_sq().numel() != p.numel())
        throw std::runtime_error("adam_step: optimiser state does not match its parameter's size");
      if (!fusable(st.exp_avg()) || !fusable(st.exp_avg_sq())) {
        // State restored in another layout: make it ours (same values).
        st.exp_avg(st.exp_avg().to(torch::kFloat).contiguous());
        st.exp_avg_sq(st.exp_avg_sq().to(torch::kFloat).contiguous());
      }
      st.step(st.step() + 1);
      const double bc1 = 1.0 - std::pow(b1, static_cast<double>(st.step()));
      const double bc2 = 1.0 - std::pow(b2, static_cast<double>(st.step()));
      update(p.data_ptr<float>(), p.grad().data_ptr<float>(), st.exp_avg().data_ptr<float>(),
             st.exp_avg_sq().data_ptr<float>(), p.numel(), static_cast<float>(b1), static_cast<float>(b2),
             static_cast<float>(o.eps()), static_cast<float>(o.weight_decay()), static_cast<float>(o.lr() / bc1),
             static_cast<float>(std::sqrt(bc2)));
    }
  }
}

}  // namespace gap::trainer_policy
