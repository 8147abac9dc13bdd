#pragma once
// Internal header (includes torch): the vision-proprioception policy network. Only the
// policy's own .cpp files, its tests and its benchmark include it.

#include <torch/torch.h>

#include <string>
#include <vector>

#include "gap/trainer_policy/config.hpp"

namespace gap::trainer_policy {

/// How dense() multiplies. kAuto, the default, is the measured choice (docs/RESULTS.md,
/// "Kernels"): torch::linear when an optimised BLAS (OpenBLAS) provides sgemm, as `./run setup`
/// installs, where it takes 0.15-0.5x the time of a 1x1 convolution at every shape of the
/// network; else (Debian's reference netlib BLAS, 3-12x slower than oneDNN) the convolution.
enum class DenseKernel { kAuto, kBlas, kOneDnn };
/// Process-wide (gap-bench train --dense); default kAuto.
void set_dense_kernel(DenseKernel k);
/// The kernel dense() uses now (kAuto resolved).
DenseKernel dense_kernel();
/// The BLAS library that provides sgemm in this process, e.g.
/// "/usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3", and whether it is OpenBLAS.
std::string blas_library();
bool blas_is_openblas();
/// at::set_num_threads(n), and the same count for a pthreads OpenBLAS
/// (libopenblas0-pthread), whose own pool ignores torch's setting: with it, 1 torch thread
/// still ran 2 BLAS threads and took twice the CPU time (the OpenMP build follows torch).
void set_compute_threads(int n);

/// Process-wide: whether the transformers' attention products use small_bmm
/// (small_matmul.hpp; default) or ATen's bmm (gap-bench train --attention bmm).
void set_small_bmm(bool on);
bool small_bmm_enabled();

/// y = x W^T + b over the last dimension of x (weight [out][in]), the network's every dense
/// layer, through dense_kernel() (kOneDnn: a 1x1 convolution for 16 rows or more).
torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

/// Network inputs of one batch.
struct NetInputs {
  torch::Tensor images;     ///< uint8 [B][H][C][h][w][3]
  torch::Tensor state;      ///< float [B][H][7], normalised
  torch::Tensor keep;       ///< float [B] (1 keep, 0 drop proprioception) or undefined
  torch::Tensor grad_coef;  ///< float [B]: GAP's factor on the proprioceptive features' gradient, or undefined
};

/// Network outputs.
struct NetOutputs {
  torch::Tensor pred;              ///< [B][L][8] normalised actions
  torch::Tensor aux_loss;          ///< scalar (method aux), else undefined
  torch::Tensor proprio_features;  ///< [B][d] output of the proprioception chunk, or undefined
  torch::Tensor vision_features;   ///< [B][d] z_v, output of the vision chunk as it enters the fusion
};

/// Per-frame image encoder: a small stride-2 CNN or ResNet-18, GroupNorm throughout.
class ImageEncoderImpl : public torch::nn::Module {
 public:
  explicit ImageEncoderImpl(const ModelConfig& c);
  /// [N][3][h][w] float -> [N][feature_dim]
  torch::Tensor forward(torch::Tensor x);

 private:
  torch::nn::Sequential body_{nullptr};
  torch::nn::Linear out_{nullptr};
  bool flatten_ = false;
};
TORCH_MODULE(ImageEncoder);

/// A stack of independently initialised post-norm transformer encoder layers over
/// [S][B][d] (libtorch's TransformerEncoder clones one layer, so all start identical).
class TemporalTransformerImpl : public torch::nn::Module {
 public:
  TemporalTransformerImpl(const ModelConfig& c);
  torch::Tensor forward(torch::Tensor x);

 private:
  std::vector<torch::nn::TransformerEncoderLayer> layers_;
};
TORCH_MODULE(TemporalTransformer);

/// The whole policy: vision chunk, proprioception chunk, fusion, head (and aux predictor).
class PolicyNetImpl : public torch::nn::Module {
 public:
  explicit PolicyNetImpl(const ModelConfig& c);
  /// encode_frames() of all B x H x C frames of `in.images`, then forward_tokens().
  NetOutputs forward(const NetInputs& in);
  /// uint8 frames [N][h][w][3] -> [N][d] frame tokens (image encoder and projection): the only
  /// per-frame work, so a caller that sees each frame in H successive histories (gap-infer)
  /// can encode it once and keep its token.
  torch::Tensor encode_frames(const torch::Tensor& frames);
  /// The network from frame tokens [B][H][C][d] (encode_frames' rows, history-major then
  /// camera) and `in.state` (`in.images` is not read).
  NetOutputs forward_tokens(const torch::Tensor& tokens, const NetInputs& in);

  const ModelConfig& config() const noexcept { return cfg_; }
  /// Parameters of the vision chunk (encoder, projection, embeddings, transformer).
  std::vector<torch::Tensor> vision_parameters() const;
  /// Parameters of the proprioception chunk (MLP, embedding, transformer); empty for vision.
  std::vector<torch::Tensor> proprio_parameters() const;
  /// Everything else: fusion, head, aux predictor.
  std::vector<torch::Tensor> head_parameters() const;

 private:
  ModelConfig cfg_;
  int64_t fused_dim_ = 0;
  // Vision chunk.
  ImageEncoder encoder_{nullptr};
  torch::nn::Linear vproj_{nullptr};
  torch::Tensor cam_embed_, vtime_embed_;
  TemporalTransformer vtrans_{nullptr};
  // Proprioception chunk.
  torch::nn::Sequential pmlp_{nullptr};
  torch::Tensor ptime_embed_;
  TemporalTransformer ptrans_{nullptr};
  // Fusion and head.
  torch::nn::Linear film_{nullptr};
  torch::nn::Sequential head_{nullptr};
  torch::nn::Sequential aux_{nullptr};
  std::vector<torch::Tensor> vparams_, pparams_;
};
TORCH_MODULE(PolicyNet);

}  // namespace gap::trainer_policy
