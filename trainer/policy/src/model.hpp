#pragma once
// Internal header (includes torch): the vision-proprioception policy network. Only the
// policy's own .cpp files, its tests and its benchmark include it.

#include <torch/torch.h>

#include <vector>

#include "gap/trainer_policy/config.hpp"

namespace gap::trainer_policy {

/// y = x W^T + b over the last dimension of x (weight [out][in]), the network's every dense
/// layer: on the CPU a 1x1 convolution (oneDNN) for 16 rows or more, else torch::linear.
torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);
/// Process-wide: false sends every dense() to torch::linear (the build's BLAS), to measure
/// the kernel choice (gap-bench train --dense blas). Default true.
void set_onednn_dense(bool on);
bool onednn_dense();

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
  NetOutputs forward(const NetInputs& in);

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
