#include "gap/inference/checkpoint_backend.hpp"

#include <filesystem>
#include <stdexcept>

#include "gap/trainer/phase_model.hpp"
#include "gap/trainer_policy/policy.hpp"

namespace gap::inference {

namespace {

class CheckpointPolicy final : public PolicyBackend {
 public:
  CheckpointPolicy(gap::trainer_policy::Policy policy, std::string id, std::string device)
      : policy_(std::move(policy)), id_(std::move(id)), device_(std::move(device)) {
    const auto& c = policy_.config();
    for (const auto& name : c.cameras) cameras_.push_back({name, c.data_width, c.data_height});
    obs_.states.resize(static_cast<size_t>(c.history));
    obs_.images.assign(cameras_.size(), std::vector<std::vector<uint8_t>>(static_cast<size_t>(c.history)));
    // Always with ids (0 where unknown): the policy then encodes step by step in both cache
    // modes, which is what makes their chunks bit-identical.
    obs_.frame_ids.assign(cameras_.size(), std::vector<uint64_t>(static_cast<size_t>(c.history)));
    obs_.width = c.data_width;
    obs_.height = c.data_height;
  }
  std::string model_id() const override { return id_; }
  std::string device() const override { return device_; }
  int history() const override { return policy_.config().history; }
  int horizon() const override { return policy_.config().horizon; }
  double dt() const override { return 0.1; }
  std::vector<CameraInput> cameras() const override { return cameras_; }

  bool act(const std::vector<const Observation*>& history, std::vector<ChunkStep>* out) override {
    const size_t h = history.size();
    obs_.states.resize(h);
    for (auto& cam : obs_.images) cam.resize(h);
    for (auto& ids : obs_.frame_ids) ids.resize(h);
    for (size_t i = 0; i < h; ++i) {
      const Observation& o = *history[i];
      obs_.states[i] = o.state;
      for (size_t c = 0; c < cameras_.size(); ++c) {
        obs_.images[c][i] = o.images.at(c);
        obs_.frame_ids[c][i] = c < o.frame_ids.size() ? o.frame_ids[c] : 0;
      }
    }
    if (h > 0)
      for (size_t k = 0; k < 4; ++k) obs_.orientation[k] = static_cast<float>(history[h - 1]->ee_orientation[k]);
    gap::trainer_policy::ActionChunk chunk;
    try {
      chunk = policy_.act(obs_);
    } catch (const std::exception&) {
      return false;
    }
    if (chunk.horizon <= 0 || chunk.actions.size() != static_cast<size_t>(chunk.horizon) * 8) return false;
    out->resize(static_cast<size_t>(chunk.horizon));
    for (int i = 0; i < chunk.horizon; ++i) {
      const float* a = &chunk.actions[static_cast<size_t>(i) * 8];
      ChunkStep& s = (*out)[static_cast<size_t>(i)];
      s.position = {a[0], a[1], a[2]};
      s.orientation = {a[3], a[4], a[5], a[6]};
      s.gripper = a[7];
    }
    return true;
  }

  void set_frame_cache(bool on) override { policy_.set_frame_cache(on); }
  BackendStats stats() const override { return policy_.frame_cache_stats(); }

 private:
  gap::trainer_policy::Policy policy_;
  std::string id_;
  std::string device_;
  std::vector<CameraInput> cameras_;
  gap::trainer_policy::Observation obs_;
};

class CheckpointPhase final : public PhaseEstimator {
 public:
  CheckpointPhase(gap::trainer::PhaseModel model, std::string id)
      : model_(std::move(model)), online_(model_), id_(std::move(id)) {}
  std::string model_id() const override { return id_; }
  double update(const gap::trainer::State7& state) override { return online_.step(state); }
  int lag() const override { return 1; }  // step(s_t) returns rho_{t-1}: forward differences
  void reset() override { online_.reset(); }

 private:
  gap::trainer::PhaseModel model_;
  gap::trainer::PhaseModel::Online online_;
  std::string id_;
};

}  // namespace

CheckpointBackends load_checkpoint(const std::string& path, const std::string& device, int threads) {
  auto policy = gap::trainer_policy::Policy::load(path, device, threads);
  const std::string id = std::filesystem::path(path).stem().string();
  CheckpointBackends out;
  if (!policy.phase_model().empty()) out.phase = std::make_unique<CheckpointPhase>(gap::trainer::PhaseModel::from_bytes(policy.phase_model()), id + ":phase");
  out.policy = std::make_unique<CheckpointPolicy>(std::move(policy), id, device);
  return out;
}

}  // namespace gap::inference
