#pragma once
/// @file config.hpp
/// Configuration of the vision-proprioception policy and of its training (docs/policy.md).
/// Torch-free: gap-infer, tools and the CLI include this without pulling in libtorch.

#include <cstdint>
#include <string>
#include <vector>

namespace gap::trainer_policy {

/// How the proprioception branch is used during training (the paper's baselines).
enum class Method {
  kVision,  ///< no proprioception input at all
  kConcat,  ///< vision + proprioception, no adjustment
  kGap,     ///< vision + proprioception with GAP's phase-guided gradient adjustment
  kMask,    ///< drop the proprioceptive features per sample with probability p (RDT-1B)
  kAux      ///< auxiliary loss: predict the next frame's visual features (HumanPlus)
};
/// How the two chunks' features are combined before the head.
enum class Fusion { kConcat, kSum, kFilm };
/// GAP coefficient: `eq5` = lambda (1 - rho) as printed; `linear` = 1 - lambda rho.
enum class GapFormula { kEq5, kLinear };
/// Where the coefficient acts: on the gradient of the proprioceptive features (backward
/// hook), on the learning rate of the proprioception parameter group, or both.
enum class GapApply { kGrad, kLr, kBoth };
/// Per-sample coefficients or their batch mean (Algorithm 1).
enum class GapReduce { kSample, kBatch };
/// Where GAP's rho comes from (docs/policy.md, "GAP ablations"): `lstm` the dataset's rho.f32
/// as `gap-train phases` wrote it (CPD + LSTM by default); `expert` a transition indicator from
/// the expert's own phase labels (expert_phase.i32): 1 within GapOptions::expert_window ticks
/// of a change of expert phase, else 0; `constant` GapOptions::rho_value for every sample.
enum class GapRho { kLstm, kExpert, kConstant };
/// Action targets: `kRelative` position relative to the current end-effector position
/// (orientation absolute); `kRelativePose` position and orientation relative to the current
/// pose (q_target = q_rel * q_current, base frame; needs the dataset's ee_quat); `kAbsolute`.
enum class ActionFrame { kRelative, kAbsolute, kRelativePose };

/// The spellings of the enums (command line, train.toml, checkpoints), in the order help
/// lists them; the parsers and to_string() below and the option binding use these tables.
template <typename E>
struct Spelling {
  const char* name;
  E value;
};
inline constexpr Spelling<Method> kMethodSpellings[] = {{"vision", Method::kVision}, {"concat", Method::kConcat},
                                                         {"gap", Method::kGap},       {"mask", Method::kMask},
                                                         {"aux", Method::kAux}};
inline constexpr Spelling<Fusion> kFusionSpellings[] = {
    {"concat", Fusion::kConcat}, {"sum", Fusion::kSum}, {"film", Fusion::kFilm}};
inline constexpr Spelling<GapFormula> kGapFormulaSpellings[] = {{"eq5", GapFormula::kEq5}, {"linear", GapFormula::kLinear}};
inline constexpr Spelling<GapApply> kGapApplySpellings[] = {
    {"grad", GapApply::kGrad}, {"lr", GapApply::kLr}, {"both", GapApply::kBoth}};
inline constexpr Spelling<GapReduce> kGapReduceSpellings[] = {{"sample", GapReduce::kSample}, {"batch", GapReduce::kBatch}};
inline constexpr Spelling<GapRho> kGapRhoSpellings[] = {
    {"lstm", GapRho::kLstm}, {"expert", GapRho::kExpert}, {"constant", GapRho::kConstant}};
inline constexpr Spelling<ActionFrame> kActionFrameSpellings[] = {
    {"relative", ActionFrame::kRelative}, {"relative_pose", ActionFrame::kRelativePose}, {"absolute", ActionFrame::kAbsolute}};
/// The names preset_config() knows.
inline constexpr const char* kPresetNames[] = {"paper", "cpu-small"};

/// Everything needed to rebuild the network and to map raw observations to its inputs and
/// its outputs back to actions; stored in every checkpoint.
struct ModelConfig {
  std::string preset = "cpu-small";
  /// The one default method of policy training (gap-train-policy, `gap-train policy`,
  /// [policy] of config/train.toml): GAP, what this stack is for. Callers that want a
  /// baseline pass it (`--method concat`, `c.method = Method::kConcat`).
  Method method = Method::kGap;
  Fusion fusion = Fusion::kConcat;
  int history = 5;   ///< H observations
  int horizon = 9;   ///< L actions per chunk (from the dataset)
  std::vector<std::string> cameras;  ///< dataset camera names, in input order
  int data_height = 96, data_width = 96;    ///< resolution of the dataset's frames
  int image_height = 32, image_width = 32;  ///< network input (frames are resized to it)
  std::string encoder = "convnet";          ///< "convnet" or "resnet18"
  std::vector<int> conv_channels = {8, 16, 32};  ///< convnet: channels of its stride-2 convs
  int feature_dim = 64;     ///< per-frame encoder output (512 for ResNet-18)
  int d_model = 64;         ///< transformer width of both chunks
  int layers = 4;           ///< transformer layers of each chunk
  int heads = 4;
  int ff_dim = 128;         ///< transformer feed-forward width
  double dropout = 0.0;
  int proprio_hidden = 64;  ///< proprioception MLP width
  int head_hidden = 128;    ///< head MLP width
  ActionFrame action_frame = ActionFrame::kRelative;
  double mask_prob = 0.3;   ///< method mask: drop probability (not set by presets)
  double aux_weight = 0.1;  ///< method aux: weight of the auxiliary loss (not set by presets)
  int group_norm_groups = 8;
  /// Normalisation (filled from the training set): state 7, action 8 (in action_frame).
  std::vector<float> state_mean, state_std, action_mean, action_std;
  /// Reference quaternion (w, x, y, z): targets are sign-flipped to a positive dot with it
  /// so that q and -q do not both appear as regression targets.
  std::vector<float> quat_ref = {1.f, 0.f, 0.f, 0.f};
  /// The two gripper targets of the demonstrations {closed, open} (their min and max). The
  /// network regresses the gripper like any target, but an action is one of the two: the
  /// output is snapped to the nearer level (the demonstrator's gripper is binary, and the
  /// regressed mean of open and closed, 0.5, is neither). Empty: not snapped.
  std::vector<float> gripper_levels;
};

/// GAP's options (GAP-METHOD.md, "Gradient adjustment").
struct GapOptions {
  double lambda = 0.3;
  double active_fraction = 0.5;  ///< fraction of training steps during which GAP acts
  GapFormula formula = GapFormula::kLinear;
  GapApply apply = GapApply::kGrad;
  GapReduce reduce = GapReduce::kSample;
  GapRho rho = GapRho::kLstm;  ///< the source of rho (ablation; default: the dataset's rho.f32)
  double rho_value = 0.5;      ///< rho of every sample for rho = constant
  /// rho = expert: a sample is a transition (rho 1) when a change of expert phase (the first
  /// tick k of a new phase, both phases known) lies within this many ticks, |t - k| <= window.
  int expert_window = 2;
};

/// One training run (`gap-train policy`, `gap-train-policy`). The defaults here are the
/// command line's and config/train.toml's: trainer/apps/policy_options.hpp binds every
/// option (config key, flag, help, range) to these fields once.
struct TrainOptions {
  std::string data;  ///< dataset directory
  std::string out;   ///< checkpoint file; diagnostics go to OUT.jsonl and OUT.png
  ModelConfig model;
  /// Network input side [px] for resolve_model(): 0 keeps the preset's (cpu-small 32, paper 96).
  int image_size = 0;
  int epochs = 100;
  int batch = 128;         ///< global batch (split over ranks)
  double lr = 3e-4;
  double weight_decay = 0.0;
  uint64_t seed = 0;
  std::string device = "cpu";  ///< "cpu" or "cuda" (also "cuda:N")
  bool resume = false;
  int world_size = 1, rank = 0;
  std::string master = "127.0.0.1:29500";
  int threads = 0;          ///< intra-op threads; 0: all cores (divided by local ranks)
  int loader_threads = 2;   ///< background batch assembly
  /// Random shift in network-input pixels (0: off; -1: auto, 4 px per 96 px of input,
  /// rounded: 1 at 32 px, 3 at 64, 4 at 96, so the shift is the same fraction of the view).
  int augment_shift = -1;
  GapOptions gap;
  int max_steps_per_epoch = 0;   ///< 0: the whole training set per epoch
  int max_val_batches = 20;
  int diag_batches = 2;          ///< batches used for the per-phase gradient norms
  /// The diagnostics' reference rho (which samples count as transitions): "auto" the dataset's
  /// rho.f32 when it has phase labels, else the expert indicator (GapOptions::expert_window);
  /// "dataset" or "expert" that one (refused when the dataset lacks it).
  std::string diag_rho = "auto";
  int stop_after_epochs = 0;     ///< >0: stop (checkpoint written) after this many epochs
  bool progress = true;          ///< progress bar on stderr
  std::string phase_model;       ///< optional phase-model file stored in the checkpoint
};

/// The named presets `paper` and `cpu-small` (docs/policy.md).
/// @throws std::invalid_argument for an unknown name.
ModelConfig preset_config(const std::string& name);
/// Sets the network's architecture (encoder, sizes, input side, dropout, ...) to the preset
/// `c.preset`, keeping what the preset does not choose (method, fusion, action frame,
/// mask_prob, aux_weight, data fields). @throws std::invalid_argument for an unknown name.
void apply_preset(ModelConfig& c);
/// `o.model` as the options ask: apply_preset(), then `o.image_size` when > 0.
/// @throws std::invalid_argument (unknown preset, image_size 1..7).
void resolve_model(TrainOptions& o);

/// Parsers for the command-line spellings; @throws std::invalid_argument.
Method parse_method(const std::string& s);
Fusion parse_fusion(const std::string& s);
GapFormula parse_gap_formula(const std::string& s);
GapApply parse_gap_apply(const std::string& s);
GapReduce parse_gap_reduce(const std::string& s);
GapRho parse_gap_rho(const std::string& s);
ActionFrame parse_action_frame(const std::string& s);
/// Spellings, the inverse of the parsers.
std::string to_string(Method m);
std::string to_string(Fusion f);
std::string to_string(GapFormula f);
std::string to_string(GapApply a);
std::string to_string(GapReduce r);
std::string to_string(GapRho r);
std::string to_string(ActionFrame a);

/// The shift in pixels that `augment_shift` means for the network input of `model`.
int effective_augment_shift(int augment_shift, const ModelConfig& model) noexcept;

/// True if the method feeds proprioception to the network.
bool uses_proprio(Method m) noexcept;

/// ModelConfig <-> JSON text (the checkpoint's "config"). @throws std::runtime_error.
std::string to_json(const ModelConfig& c);
ModelConfig model_config_from_json(const std::string& text);
/// GapOptions and TrainOptions as JSON text (for the checkpoint and the JSONL header).
std::string to_json(const TrainOptions& o);

/// GAP's coefficient for one sample: lambda (1 - rho) (eq5) or 1 - lambda rho (linear),
/// clamped to [0, 1].
double gap_coefficient(double rho, const GapOptions& g) noexcept;
/// Whether GAP acts at global step `step` of `total_steps` (the first active_fraction).
bool gap_active(int64_t step, int64_t total_steps, const GapOptions& g) noexcept;

}  // namespace gap::trainer_policy
