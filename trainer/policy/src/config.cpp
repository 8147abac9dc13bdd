// Presets, spellings and JSON of the policy configuration (torch-free).
#include "gap/trainer_policy/config.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <algorithm>
#include <stdexcept>

namespace gap::trainer_policy {
using nlohmann::json;

ModelConfig preset_config(const std::string& name) {
  ModelConfig c;
  c.preset = name;
  apply_preset(c);
  return c;
}

void resolve_model(TrainOptions& o) {
  apply_preset(o.model);
  if (o.image_size > 0) {
    if (o.image_size < 8) throw std::invalid_argument("image_size must be 0 or at least 8");
    o.model.image_height = o.model.image_width = o.image_size;
  }
}

void apply_preset(ModelConfig& c) {
  const std::string& name = c.preset;
  if (name == "cpu-small") {
    // Same shape as `paper` (per-frame CNN -> features -> 4-layer temporal transformer per
    // chunk, 3-layer MLPs), sized for 2 cores: a batch of 64 samples is 640 frames (5 steps
    // x 2 cameras), so the encoder dominates; 32x32 input and 3 stride-2 convs of 8-32
    // channels keep a step well under a second (docs/policy.md has the measurements).
    c.image_height = c.image_width = 32;
    c.encoder = "convnet";
    c.conv_channels = {8, 16, 32};
    c.feature_dim = 64;
    c.d_model = 64;
    c.layers = 4;
    c.heads = 4;
    c.ff_dim = 128;
    c.dropout = 0.0;
    c.proprio_hidden = 64;
    c.head_hidden = 128;
    c.group_norm_groups = 8;
  } else if (name == "paper") {
    // The paper's networks: ResNet-18 per frame (512-d) and 4-layer transformers of width
    // 256. GroupNorm replaces BatchNorm (as robomimic / Diffusion Policy do) so that a
    // sample's output does not depend on the rest of its batch, which keeps data-parallel
    // training equal to single-process training with the same global batch.
    c.image_height = c.image_width = 96;
    c.encoder = "resnet18";
    c.feature_dim = 512;
    c.d_model = 256;
    c.layers = 4;
    c.heads = 8;
    c.ff_dim = 1024;
    c.dropout = 0.1;
    c.proprio_hidden = 256;
    c.head_hidden = 512;
    c.group_norm_groups = 32;
  } else {
    std::string names;
    for (const char* n : kPresetNames) names += std::string(names.empty() ? "" : " | ") + n;
    throw std::invalid_argument("unknown preset '" + name + "' (" + names + ")");
  }
}

namespace {
template <typename E, size_t N>
E parse_enum(const std::string& s, const Spelling<E> (&table)[N], const char* what) {
  for (const auto& [name, value] : table)
    if (s == name) return value;
  std::string names;
  for (const auto& [name, value] : table) names += std::string(names.empty() ? "" : " | ") + name;
  throw std::invalid_argument(std::string("unknown ") + what + " '" + s + "' (" + names + ")");
}
template <typename E, size_t N>
std::string enum_name(E v, const Spelling<E> (&table)[N]) {
  for (const auto& [name, value] : table)
    if (v == value) return name;
  return "?";
}
}  // namespace

Method parse_method(const std::string& s) { return parse_enum(s, kMethodSpellings, "method"); }
Fusion parse_fusion(const std::string& s) { return parse_enum(s, kFusionSpellings, "fusion"); }
GapFormula parse_gap_formula(const std::string& s) { return parse_enum(s, kGapFormulaSpellings, "GAP formula"); }
GapApply parse_gap_apply(const std::string& s) { return parse_enum(s, kGapApplySpellings, "GAP application"); }
GapReduce parse_gap_reduce(const std::string& s) { return parse_enum(s, kGapReduceSpellings, "GAP reduction"); }
GapRho parse_gap_rho(const std::string& s) { return parse_enum(s, kGapRhoSpellings, "GAP rho source"); }
ActionFrame parse_action_frame(const std::string& s) { return parse_enum(s, kActionFrameSpellings, "action frame"); }
std::string to_string(Method m) { return enum_name(m, kMethodSpellings); }
std::string to_string(Fusion f) { return enum_name(f, kFusionSpellings); }
std::string to_string(GapFormula f) { return enum_name(f, kGapFormulaSpellings); }
std::string to_string(GapApply a) { return enum_name(a, kGapApplySpellings); }
std::string to_string(GapReduce r) { return enum_name(r, kGapReduceSpellings); }
std::string to_string(GapRho r) { return enum_name(r, kGapRhoSpellings); }
std::string to_string(ActionFrame a) { return enum_name(a, kActionFrameSpellings); }

int effective_augment_shift(int augment_shift, const ModelConfig& model) noexcept {
  if (augment_shift >= 0) return augment_shift;
  const int side = std::min(model.image_height, model.image_width);
  return std::max(0, static_cast<int>(std::lround(4.0 * side / 96.0)));
}

bool uses_proprio(Method m) noexcept { return m != Method::kVision; }

std::string to_json(const ModelConfig& c) {
  json j;
  j["format"] = "gap-policy-config";
  j["version"] = 1;
  j["preset"] = c.preset;
  j["method"] = to_string(c.method);
  j["fusion"] = to_string(c.fusion);
  j["history"] = c.history;
  j["horizon"] = c.horizon;
  j["cameras"] = c.cameras;
  j["data_height"] = c.data_height;
  j["data_width"] = c.data_width;
  j["image_height"] = c.image_height;
  j["image_width"] = c.image_width;
  j["encoder"] = c.encoder;
  j["conv_channels"] = c.conv_channels;
  j["feature_dim"] = c.feature_dim;
  j["d_model"] = c.d_model;
  j["layers"] = c.layers;
  j["heads"] = c.heads;
  j["ff_dim"] = c.ff_dim;
  j["dropout"] = c.dropout;
  j["proprio_hidden"] = c.proprio_hidden;
  j["head_hidden"] = c.head_hidden;
  j["action_frame"] = to_string(c.action_frame);
  j["mask_prob"] = c.mask_prob;
  j["aux_weight"] = c.aux_weight;
  j["group_norm_groups"] = c.group_norm_groups;
  j["state_mean"] = c.state_mean;
  j["state_std"] = c.state_std;
  j["action_mean"] = c.action_mean;
  j["action_std"] = c.action_std;
  j["quat_ref"] = c.quat_ref;
  if (!c.gripper_levels.empty()) j["gripper_levels"] = c.gripper_levels;
  return j.dump();
}

ModelConfig model_config_from_json(const std::string& text) {
  try {
    const json j = json::parse(text);
    if (j.value("format", "") != "gap-policy-config")
      throw std::runtime_error("not a gap-policy-config");
    ModelConfig c;
    c.preset = j.at("preset").get<std::string>();
    c.method = parse_method(j.at("method").get<std::string>());
    c.fusion = parse_fusion(j.at("fusion").get<std::string>());
    c.history = j.at("history").get<int>();
    c.horizon = j.at("horizon").get<int>();
    c.cameras = j.at("cameras").get<std::vector<std::string>>();
    c.data_height = j.at("data_height").get<int>();
    c.data_width = j.at("data_width").get<int>();
    c.image_height = j.at("image_height").get<int>();
    c.image_width = j.at("image_width").get<int>();
    c.encoder = j.at("encoder").get<std::string>();
    c.conv_channels = j.at("conv_channels").get<std::vector<int>>();
    c.feature_dim = j.at("feature_dim").get<int>();
    c.d_model = j.at("d_model").get<int>();
    c.layers = j.at("layers").get<int>();
    c.heads = j.at("heads").get<int>();
    c.ff_dim = j.at("ff_dim").get<int>();
    c.dropout = j.at("dropout").get<double>();
    c.proprio_hidden = j.at("proprio_hidden").get<int>();
    c.head_hidden = j.at("head_hidden").get<int>();
    c.action_frame = parse_action_frame(j.at("action_frame").get<std::string>());
    c.mask_prob = j.at("mask_prob").get<double>();
    c.aux_weight = j.at("aux_weight").get<double>();
    c.group_norm_groups = j.at("group_norm_groups").get<int>();
    c.state_mean = j.at("state_mean").get<std::vector<float>>();
    c.state_std = j.at("state_std").get<std::vector<float>>();
    c.action_mean = j.at("action_mean").get<std::vector<float>>();
    c.action_std = j.at("action_std").get<std::vector<float>>();
    c.quat_ref = j.at("quat_ref").get<std::vector<float>>();
    if (j.contains("gripper_levels")) c.gripper_levels = j.at("gripper_levels").get<std::vector<float>>();
    if (!c.gripper_levels.empty() && c.gripper_levels.size() != 2) throw std::runtime_error("gripper_levels needs 2 values");
    return c;
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("bad policy config: ") + e.what());
  }
}

std::string to_json(const TrainOptions& o) {
  json j;
  j["data"] = o.data;
  j["out"] = o.out;
  j["epochs"] = o.epochs;
  j["batch"] = o.batch;
  j["lr"] = o.lr;
  j["weight_decay"] = o.weight_decay;
  j["seed"] = o.seed;
  j["device"] = o.device;
  j["world_size"] = o.world_size;
  j["threads"] = o.threads;
  j["loader_threads"] = o.loader_threads;
  j["augment_shift"] = o.augment_shift;
  j["max_steps_per_epoch"] = o.max_steps_per_epoch;
  j["diag_rho"] = o.diag_rho;
  j["gap"] = {{"lambda", o.gap.lambda},
              {"active_fraction", o.gap.active_fraction},
              {"formula", to_string(o.gap.formula)},
              {"apply", to_string(o.gap.apply)},
              {"reduce", to_string(o.gap.reduce)},
              {"rho", to_string(o.gap.rho)},
              {"rho_value", o.gap.rho_value},
              {"expert_window", o.gap.expert_window}};
  j["model"] = json::parse(to_json(o.model));
  return j.dump();
}

double gap_coefficient(double rho, const GapOptions& g) noexcept {
  const double c = g.formula == GapFormula::kEq5 ? g.lambda * (1.0 - rho) : 1.0 - g.lambda * rho;
  return std::clamp(c, 0.0, 1.0);
}

bool gap_active(int64_t step, int64_t total_steps, const GapOptions& g) noexcept {
  return static_cast<double>(step) < g.active_fraction * static_cast<double>(total_steps);
}

}  // namespace gap::trainer_policy
