// The policy network (model.hpp). The Python reference in bench/trainer_policy/ mirrors it
// module for module; keep the two in step.
#include "model.hpp"
#include "small_matmul.hpp"

#include <dlfcn.h>
#include <limits.h>
#include <stdlib.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <stdexcept>

namespace gap::trainer_policy {
namespace nn = torch::nn;

namespace {

int64_t groups_for(int64_t channels, int64_t want) {
  int64_t g = std::min(want, channels);
  while (channels % g != 0) --g;
  return g;
}

// Appends conv -> GroupNorm -> ReLU (Sequentials cannot nest in libtorch).
void conv_gn_relu(nn::Sequential& s, int64_t in, int64_t out, int64_t k, int64_t stride, int64_t groups) {
  s->push_back(nn::Conv2d(nn::Conv2dOptions(in, out, k).stride(stride).padding(k / 2).bias(false)));
  s->push_back(nn::GroupNorm(nn::GroupNormOptions(groups_for(out, groups), out)));
  s->push_back(nn::ReLU());
}

// ResNet-18's basic block, GroupNorm instead of BatchNorm.
class BasicBlockImpl : public nn::Module {
 public:
  BasicBlockImpl(int64_t in, int64_t out, int64_t stride, int64_t groups) {
    c1_ = register_module("conv1", nn::Conv2d(nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false)));
    n1_ = register_module("gn1", nn::GroupNorm(nn::GroupNormOptions(groups_for(out, groups), out)));
    c2_ = register_module("conv2", nn::Conv2d(nn::Conv2dOptions(out, out, 3).stride(1).padding(1).bias(false)));
    n2_ = register_module("gn2", nn::GroupNorm(nn::GroupNormOptions(groups_for(out, groups), out)));
    if (stride != 1 || in != out)
      down_ = register_module("down", nn::Sequential(
          nn::Conv2d(nn::Conv2dOptions(in, out, 1).stride(stride).bias(false)),
          nn::GroupNorm(nn::GroupNormOptions(groups_for(out, groups), out))));
  }
  torch::Tensor forward(torch::Tensor x) {
    torch::Tensor y = torch::relu(n1_(c1_(x)));
    y = n2_(c2_(y));
    return torch::relu(y + (down_ ? down_->forward(x) : x));
  }

 private:
  nn::Conv2d c1_{nullptr}, c2_{nullptr};
  nn::GroupNorm n1_{nullptr}, n2_{nullptr};
  nn::Sequential down_{nullptr};
};
TORCH_MODULE(BasicBlock);

nn::Sequential mlp3(int64_t in, int64_t hidden, int64_t out) {
  return nn::Sequential(nn::Linear(in, hidden), nn::ReLU(), nn::Linear(hidden, hidden), nn::ReLU(),
                        nn::Linear(hidden, out));
}

// A Sequential of Linear / ReLU (mlp3) through dense(); other modules as they are.
torch::Tensor mlp_forward(nn::Sequential& s, torch::Tensor x) {
  for (auto& m : *s) {
    if (const auto* l = m.ptr()->as<nn::Linear>())
      x = dense(x, l->weight, l->bias);
    else
      x = m.forward(x);
  }
  return x;
}

bool active(double p, bool training) { return training && p > 0.0; }

std::atomic<bool> g_small_bmm{true};

// The attention's two batched products: small_bmm for its tiny matrices, else ATen's bmm.
torch::Tensor attention_bmm(const torch::Tensor& a, const torch::Tensor& b) {
  if (g_small_bmm.load(std::memory_order_relaxed) && small_bmm_applies(a, b)) return small_bmm(a, b);
  return torch::bmm(a, b);
}

// One post-norm encoder layer, computed op for op as PyTorch's nn.TransformerEncoderLayer
// (1.13, training path, ReLU, need_weights=False) from the libtorch layer's parameters.
// libtorch's own forward computes the same function less efficiently: its F::linear splits
// 3-D inputs into matmul + add (Python's fuses them into addmm), its attention compares
// query, key and value element-wise (torch::equal, twice) to detect self-attention and
// always averages the attention weights over the heads for a caller that drops them.
torch::Tensor encoder_layer_forward(nn::TransformerEncoderLayer& layer, const torch::Tensor& x) {
  auto& L = *layer;
  const auto& mha = *L.self_attn;
  const int64_t S = x.size(0), N = x.size(1), E = x.size(2);
  const int64_t heads = mha.options.num_heads(), hd = E / heads;
  const bool train = L.is_training();
  const double p = L.options.dropout(), pa = mha.options.dropout();
  const auto qkv = dense(x, mha.in_proj_weight, mha.in_proj_bias).chunk(3, -1);
  const torch::Tensor q = qkv[0].contiguous().view({S, N * heads, hd}).transpose(0, 1);
  const torch::Tensor k = qkv[1].contiguous().view({S, N * heads, hd}).transpose(0, 1);
  const torch::Tensor v = qkv[2].contiguous().view({S, N * heads, hd}).transpose(0, 1);
  torch::Tensor w = attention_bmm(q / std::sqrt(static_cast<double>(hd)), k.transpose(-2, -1));
  w = torch::softmax(w, -1);
  if (active(pa, train)) w = torch::dropout(w, pa, true);
  torch::Tensor a = attention_bmm(w, v).transpose(0, 1).contiguous().view({S * N, E});
  a = dense(a, mha.out_proj->weight, mha.out_proj->bias).view({S, N, E});
  if (active(p, train)) a = torch::dropout(a, p, true);
  torch::Tensor y = L.norm1(x + a);
  torch::Tensor h = torch::relu(dense(y, L.linear1->weight, L.linear1->bias));
  if (active(p, train)) h = torch::dropout(h, p, true);
  h = dense(h, L.linear2->weight, L.linear2->bias);
  if (active(p, train)) h = torch::dropout(h, p, true);
  return L.norm2(y + h);
}

std::atomic<DenseKernel> g_dense_kernel{DenseKernel::kAuto};

}  // namespace

std::string blas_library() {
  // The library that resolves sgemm_ for libtorch (libblas.so.3 is an alternatives link).
  void* sym = dlsym(RTLD_DEFAULT, "sgemm_");
  Dl_info info{};
  if (sym == nullptr || dladdr(sym, &info) == 0 || info.dli_fname == nullptr) return "unknown";
  char real[PATH_MAX];
  return realpath(info.dli_fname, real) != nullptr ? std::string(real) : std::string(info.dli_fname);
}

bool blas_is_openblas() {
  static const bool yes = dlsym(RTLD_DEFAULT, "openblas_get_config") != nullptr;
  return yes;
}

void set_compute_threads(int n) {
  at::set_num_threads(n);
  using GetParallel = int (*)();
  using SetThreads = void (*)(int);
  const auto get_parallel = reinterpret_cast<GetParallel>(dlsym(RTLD_DEFAULT, "openblas_get_parallel"));
  const auto set_threads = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  if (get_parallel != nullptr && set_threads != nullptr && get_parallel() == 1) set_threads(n);  // 1 = pthreads
}

void set_small_bmm(bool on) { g_small_bmm.store(on); }
bool small_bmm_enabled() { return g_small_bmm.load(); }

void set_dense_kernel(DenseKernel k) { g_dense_kernel.store(k); }

DenseKernel dense_kernel() {
  const DenseKernel k = g_dense_kernel.load(std::memory_order_relaxed);
  if (k != DenseKernel::kAuto) return k;
  return blas_is_openblas() || !at::hasMKLDNN() ? DenseKernel::kBlas : DenseKernel::kOneDnn;
}

torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  const int64_t in = x.size(-1), out = weight.size(0);
  const int64_t rows = in > 0 ? x.numel() / in : 0;
  // With the reference BLAS, on the CPU, with at least 16 rows (below that, single-threaded,
  // libtorch would not pick oneDNN for a 1x1 convolution), the product runs as a 1x1
  // convolution: oneDNN's kernels, forward and backward, instead of netlib's sgemm.
  if (dense_kernel() == DenseKernel::kOneDnn && x.device().is_cpu() && x.scalar_type() == torch::kFloat32 &&
      weight.scalar_type() == torch::kFloat32 && rows >= 16 && at::globalContext().userEnabledMkldnn()) {
    std::vector<int64_t> sizes = x.sizes().vec();
    sizes.back() = out;
    return torch::conv2d(x.reshape({rows, in, 1, 1}), weight.view({out, in, 1, 1}), bias).view(sizes);
  }
  return torch::linear(x, weight, bias);  // at::linear: addmm for 2-D and contiguous 3-D inputs
}

ImageEncoderImpl::ImageEncoderImpl(const ModelConfig& c) {
  const int64_t g = c.group_norm_groups;
  body_ = nn::Sequential();
  if (c.encoder == "resnet18") {
    conv_gn_relu(body_, 3, 64, 7, 2, g);
    body_->push_back(nn::MaxPool2d(nn::MaxPool2dOptions(3).stride(2).padding(1)));
    const int64_t widths[4] = {64, 128, 256, 512};
    int64_t in = 64;
    for (int s = 0; s < 4; ++s) {
      body_->push_back(BasicBlock(in, widths[s], s == 0 ? 1 : 2, g));
      body_->push_back(BasicBlock(widths[s], widths[s], 1, g));
      in = widths[s];
    }
    body_->push_back(nn::AdaptiveAvgPool2d(nn::AdaptiveAvgPool2dOptions(1)));
    register_module("body", body_);
    out_ = register_module("out", nn::Linear(512, c.feature_dim));
  } else if (c.encoder == "convnet") {
    if (c.conv_channels.empty()) throw std::invalid_argument("convnet needs conv_channels");
    int64_t in = 3, hh = c.image_height, ww = c.image_width;
    for (int ch : c.conv_channels) {
      conv_gn_relu(body_, in, ch, 3, 2, g);
      in = ch;
      hh = (hh + 1) / 2;
      ww = (ww + 1) / 2;
    }
    register_module("body", body_);
    // Flatten rather than pool: a small map keeps where things are, which the policy needs.
    flatten_ = true;
    out_ = register_module("out", nn::Linear(in * hh * ww, c.feature_dim));
  } else {
    throw std::invalid_argument("unknown encoder '" + c.encoder + "'");
  }
}

torch::Tensor ImageEncoderImpl::forward(torch::Tensor x) {
  x = body_->forward(x);
  return torch::relu(dense(x.flatten(1), out_->weight, out_->bias));
}

TemporalTransformerImpl::TemporalTransformerImpl(const ModelConfig& c) {
  for (int i = 0; i < c.layers; ++i)
    layers_.push_back(register_module(
        "layer" + std::to_string(i),
        nn::TransformerEncoderLayer(nn::TransformerEncoderLayerOptions(c.d_model, c.heads)
                                        .dim_feedforward(c.ff_dim)
                                        .dropout(c.dropout))));
}

torch::Tensor TemporalTransformerImpl::forward(torch::Tensor x) {
  for (auto& l : layers_) x = encoder_layer_forward(l, x);
  return x;
}

PolicyNetImpl::PolicyNetImpl(const ModelConfig& c) : cfg_(c) {
  const int64_t d = c.d_model, C = static_cast<int64_t>(c.cameras.size()), H = c.history;
  if (C < 1) throw std::invalid_argument("policy: at least one camera");
  encoder_ = register_module("encoder", ImageEncoder(c));
  vproj_ = register_module("vproj", nn::Linear(c.feature_dim, d));
  cam_embed_ = register_parameter("cam_embed", torch::randn({C, d}) * 0.02);
  vtime_embed_ = register_parameter("vtime_embed", torch::randn({H, d}) * 0.02);
  vtrans_ = register_module("vtrans", TemporalTransformer(c));
  vparams_ = encoder_->parameters();
  for (auto& p : vproj_->parameters()) vparams_.push_back(p);
  vparams_.push_back(cam_embed_);
  vparams_.push_back(vtime_embed_);
  for (auto& p : vtrans_->parameters()) vparams_.push_back(p);
  fused_dim_ = d;
  if (uses_proprio(c.method)) {
    pmlp_ = register_module("pmlp", mlp3(7, c.proprio_hidden, d));
    ptime_embed_ = register_parameter("ptime_embed", torch::randn({H, d}) * 0.02);
    ptrans_ = register_module("ptrans", TemporalTransformer(c));
    pparams_ = pmlp_->parameters();
    pparams_.push_back(ptime_embed_);
    for (auto& p : ptrans_->parameters()) pparams_.push_back(p);
    if (c.fusion == Fusion::kConcat) fused_dim_ = 2 * d;
    if (c.fusion == Fusion::kFilm) film_ = register_module("film", nn::Linear(d, 2 * d));
  }
  head_ = register_module("head", mlp3(fused_dim_, c.head_hidden, static_cast<int64_t>(c.horizon) * 8));
  if (c.method == Method::kAux) aux_ = register_module("aux", mlp3(d, d, d));
}

std::vector<torch::Tensor> PolicyNetImpl::vision_parameters() const { return vparams_; }
std::vector<torch::Tensor> PolicyNetImpl::proprio_parameters() const { return pparams_; }
std::vector<torch::Tensor> PolicyNetImpl::head_parameters() const {
  std::vector<torch::Tensor> out;
  if (film_) for (auto& p : film_->parameters()) out.push_back(p);
  for (auto& p : head_->parameters()) out.push_back(p);
  if (aux_) for (auto& p : aux_->parameters()) out.push_back(p);
  return out;
}

torch::Tensor PolicyNetImpl::encode_frames(const torch::Tensor& frames) {
  const ModelConfig& c = cfg_;
  const int64_t N = frames.size(0);
  // uint8 HWC -> float CHW, centred; conversion here keeps batches 4x smaller in transit.
  // Contiguous NCHW, transposed while still uint8: the permuted view alone is channels_last,
  // which the float copy would keep, and libtorch 1.13's GroupNorm (forward and backward)
  // and convolution backward are several times slower on channels_last tensors.
  torch::Tensor x = frames.reshape({N, c.image_height, c.image_width, 3})
                        .permute({0, 3, 1, 2})
                        .contiguous()
                        .to(torch::kFloat32)
                        .div_(255.0)
                        .sub_(0.5)
                        .div_(0.25);
  return dense(encoder_(x), vproj_->weight, vproj_->bias);
}

NetOutputs PolicyNetImpl::forward(const NetInputs& in) {
  const ModelConfig& c = cfg_;
  const int64_t B = in.images.size(0), H = c.history, C = static_cast<int64_t>(c.cameras.size());
  return forward_tokens(encode_frames(in.images.reshape({B * H * C, c.image_height, c.image_width, 3}))
                            .reshape({B, H, C, c.d_model}),
                        in);
}

NetOutputs PolicyNetImpl::forward_tokens(const torch::Tensor& f, const NetInputs& in) {
  const ModelConfig& c = cfg_;
  const int64_t B = f.size(0), H = c.history, C = static_cast<int64_t>(c.cameras.size());
  const int64_t d = c.d_model;
  torch::Tensor tok = f + cam_embed_.reshape({1, 1, C, d}) + vtime_embed_.reshape({1, H, 1, d});
  tok = vtrans_(tok.reshape({B, H * C, d}).transpose(0, 1));            // [H*C][B][d]
  torch::Tensor zv = tok.slice(0, (H - 1) * C, H * C).mean(0);        // current step's tokens
  NetOutputs out;
  out.vision_features = zv;
  torch::Tensor z = zv;
  if (uses_proprio(c.method)) {
    torch::Tensor p = mlp_forward(pmlp_, in.state) + ptime_embed_.reshape({1, H, d});
    torch::Tensor zs = ptrans_(p.transpose(0, 1)).select(0, H - 1);   // [B][d]
    if (in.grad_coef.defined()) {
      // GAP: scale sample k's gradient into the proprioception chunk by c_k; the forward
      // value and every other path (vision chunk, fusion, head) are untouched.
      const torch::Tensor coef = in.grad_coef.reshape({B, 1}).detach();
      zs.register_hook([coef](torch::Tensor g) { return g * coef; });
    }
    out.proprio_features = zs;
    if (in.keep.defined()) zs = zs * in.keep.reshape({B, 1});
    if (c.fusion == Fusion::kConcat) {
      z = torch::cat({zv, zs}, 1);
    } else if (c.fusion == Fusion::kSum) {
      z = zv + zs;
    } else {
      const auto gb = dense(zs, film_->weight, film_->bias).chunk(2, 1);
      z = zv * (1 + gb[0]) + gb[1];
    }
  }
  out.pred = mlp_forward(head_, z).reshape({B, c.horizon, 8});
  if (aux_) {
    // HumanPlus-style auxiliary task: predict the next frame's visual features from the
    // current ones (target detached so that it cannot collapse to a constant).
    torch::Tensor fm = f.mean(2);  // [B][H][d], cameras averaged
    torch::Tensor predf = mlp_forward(aux_, fm.slice(1, 0, H - 1));
    out.aux_loss = torch::mse_loss(predf, fm.slice(1, 1, H).detach());
  }
  return out;
}

}  // namespace gap::trainer_policy
