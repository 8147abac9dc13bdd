#pragma once
// Small synthetic datasets for the policy tests and benchmarks: a reach-then-descend task
// whose target is visible only in the images, so both modalities matter. Written with
// trainer part 1's DatasetWriter and write_phase_labels.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer_policy/config.hpp"

namespace gap::trainer_policy::testing {

struct SyntheticSpec {
  int episodes = 6;
  int length = 24;       ///< steps per episode; the transition is at length / 2
  int cameras = 2;
  int size = 16;         ///< image side [px]
  int horizon = 9;
  uint64_t seed = 1;
  double yaw_rate = 0.0;  ///< [rad per step] the tool turns about the vertical (orientation targets)
  bool expert_phases = true;  ///< expert phase 0 up to length / 2, then 1; false: all -1 (unknown)
  bool phase_labels = true;   ///< write rho / cpd and a "phases" section (as `gap-train phases`)
};

/// Writes the dataset into `dir` (replaced) and returns `dir`.
inline std::string make_synthetic_dataset(const std::string& dir, const SyntheticSpec& s) {
  std::filesystem::remove_all(dir);
  std::vector<trainer::CameraSpec> cams;
  const char* names[2] = {"front", "wrist"};
  for (int c = 0; c < s.cameras; ++c) cams.push_back({names[c % 2], std::string("CAMERA_") + names[c % 2], s.size, s.size});
  trainer::DatasetWriter w(dir, cams, s.horizon, 0.2, s.seed);
  std::mt19937_64 rng(s.seed);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> rho_all;
  std::vector<uint8_t> cpd_all;
  const int T = s.length, L = s.horizon, mid = T / 2;
  for (int e = 0; e < s.episodes; ++e) {
    const float tx = 0.1f * u(rng), ty = 0.1f * u(rng);
    trainer::EpisodeData ep;
    ep.info.task = "reach";
    ep.info.seed = static_cast<int64_t>(e);
    ep.info.episode = e;
    ep.info.success = true;
    std::vector<std::array<float, 3>> pos(static_cast<size_t>(T));
    for (int t = 0; t < T; ++t) {
      const float a = std::min(1.f, static_cast<float>(t) / static_cast<float>(mid));
      const float b = t <= mid ? 0.f : static_cast<float>(t - mid) / static_cast<float>(T - 1 - mid);
      pos[static_cast<size_t>(t)] = {a * tx, a * ty, 0.2f - 0.15f * b};
    }
    for (int t = 0; t < T; ++t) {
      ep.utime.push_back(static_cast<int64_t>(t) * 100000);
      const auto& p = pos[static_cast<size_t>(t)];
      const float g = t < T - 3 ? 1.f : 0.f;
      const auto yaw = [&](int k) { return static_cast<float>(s.yaw_rate * static_cast<double>(k)); };
      ep.state.push_back({p[0], p[1], p[2], 0.f, 0.f, yaw(t), g});
      ep.ee_quat.push_back({std::cos(0.5f * yaw(t)), 0.f, 0.f, std::sin(0.5f * yaw(t))});
      for (int l = 0; l < L; ++l) {
        const int k = std::min(T - 1, t + 1 + l);
        const auto& q = pos[static_cast<size_t>(k)];
        const float ga = t + 1 + l < T - 3 ? 1.f : 0.f;
        const float row[8] = {q[0], q[1], q[2], std::cos(0.5f * yaw(k)), 0.f, 0.f, std::sin(0.5f * yaw(k)), ga};
        ep.action.insert(ep.action.end(), row, row + 8);
      }
      ep.expert_phase.push_back(!s.expert_phases ? -1 : t <= mid ? 0 : 1);
      const float d = static_cast<float>(t - mid);
      rho_all.push_back(std::exp(-d * d / 4.f));
      cpd_all.push_back(t == mid ? 1 : 0);
    }
    // Camera 0 shows the target, camera 1 the gripper-target offset (a wrist view).
    const int S = s.size;
    for (int c = 0; c < s.cameras; ++c) {
      std::vector<uint8_t> img(static_cast<size_t>(T * S * S * 3), 20);
      for (int t = 0; t < T; ++t) {
        const auto& p = pos[static_cast<size_t>(t)];
        const float x = c == 0 ? tx : tx - p[0], y = c == 0 ? ty : ty - p[1];
        const int cx = std::clamp(static_cast<int>((x / 0.2f + 0.5f) * static_cast<float>(S)), 1, S - 2);
        const int cy = std::clamp(static_cast<int>((y / 0.2f + 0.5f) * static_cast<float>(S)), 1, S - 2);
        for (int yy = cy - 1; yy <= cy + 1; ++yy)
          for (int xx = cx - 1; xx <= cx + 1; ++xx) {
            uint8_t* px = img.data() + ((static_cast<size_t>(t) * S + static_cast<size_t>(yy)) * S + static_cast<size_t>(xx)) * 3;
            px[0] = 250;
            px[1] = static_cast<uint8_t>(100 + c * 100);
            px[2] = static_cast<uint8_t>(std::clamp(p[2], 0.f, 1.f) * 1000.f);
          }
      }
      ep.images.push_back(std::move(img));
    }
    w.add_episode(ep);
  }
  w.finish("{}");
  if (s.phase_labels) trainer::write_phase_labels(dir, rho_all, cpd_all, R"({"source":"synthetic"})");
  return dir;
}

/// A tiny network of the policy's shape for fast tests.
inline ModelConfig tiny_config(Method m, Fusion f, int image_size = 16) {
  ModelConfig c = preset_config("cpu-small");
  c.preset = "tiny";
  c.method = m;
  c.fusion = f;
  c.image_height = c.image_width = image_size;
  c.conv_channels = {8, 16};
  c.feature_dim = 16;
  c.d_model = 16;
  c.layers = 1;
  c.heads = 2;
  c.ff_dim = 32;
  c.proprio_hidden = 16;
  c.head_hidden = 32;
  c.group_norm_groups = 4;
  return c;
}

}  // namespace gap::trainer_policy::testing
