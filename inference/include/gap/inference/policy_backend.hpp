#pragma once
/// @file policy_backend.hpp
/// What gap-infer needs from a trained model, without libtorch in the header: a policy that
/// maps the last H observations to a chunk of L absolute end-effector targets, and a phase
/// estimator that turns the proprioceptive stream into rho. The torch implementations live in
/// checkpoint_backend.hpp (load_checkpoint); tests may supply their own.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gap/trainer/frame_cache_stats.hpp"
#include "gap/trainer/proprio.hpp"

namespace gap::inference {

/// A camera the policy reads, at the resolution it was trained on.
struct CameraInput {
  std::string name;     ///< "wrist", "front"; channel CAMERA_<NAME>
  int width = 0;        ///< [px]
  int height = 0;
};

/// One observation at a policy tick.
struct Observation {
  int64_t utime = 0;                 ///< [us] utime of the ARM_STATE it was taken at
  gap::trainer::State7 state{};      ///< continuous proprioception (ProprioTracker)
  std::array<double, 3> ee_position{};
  std::array<double, 4> ee_orientation{1, 0, 0, 0};  ///< (w, x, y, z)
  double gripper = 0.0;
  /// Per camera (in cameras() order): height x width x 3 RGB bytes at the model's resolution.
  std::vector<std::vector<uint8_t>> images;
  /// Per camera: the frame's id, unique in the process (InferNode numbers every image message
  /// it receives, and renumbers the held frames at an episode start), so equal ids are the
  /// same frame; a backend may key per-frame work on it. Missing or 0: unknown.
  std::vector<uint64_t> frame_ids;
};

/// What act() spent on images, since the backend was made (backends without a frame cache
/// report zeros): the policy's own frame-cache counters. Read between act() calls.
using BackendStats = gap::trainer::FrameCacheStats;

/// One step of a chunk: absolute TCP target in the base frame.
struct ChunkStep {
  std::array<double, 3> position{};
  std::array<double, 4> orientation{1, 0, 0, 0};  ///< unit quaternion (w, x, y, z)
  double gripper = 0.0;                            ///< opening in [0, 1]
};

class PolicyBackend {
 public:
  virtual ~PolicyBackend() = default;
  virtual std::string model_id() const = 0;
  virtual std::string device() const = 0;
  virtual int history() const = 0;   ///< H: observations per decision
  virtual int horizon() const = 0;   ///< L: steps per chunk
  virtual double dt() const = 0;     ///< [s] between steps
  virtual std::vector<CameraInput> cameras() const = 0;
  /// `history` holds history() observations, oldest first, newest last (all valid).
  /// Fills `out` with horizon() steps. Returns false if it cannot (the tick is skipped).
  virtual bool act(const std::vector<const Observation*>& history, std::vector<ChunkStep>* out) = 0;
  /// Reuse per-frame work across act() calls (infer.frame_cache); the chunks must not depend
  /// on it. Backends without such a cache ignore it.
  virtual void set_frame_cache(bool on) { (void)on; }
  virtual BackendStats stats() const { return {}; }
};

class PhaseEstimator {
 public:
  virtual ~PhaseEstimator() = default;
  virtual std::string model_id() const = 0;
  /// Feed the state of the next policy tick; returns rho in [0, 1] for the tick lag() ticks
  /// before it (a transition at tick t shows in the motion from t to t + 1).
  virtual double update(const gap::trainer::State7& state) = 0;
  /// How many ticks the estimate trails the newest state (0 or 1).
  virtual int lag() const { return 0; }
  /// Start of a new episode.
  virtual void reset() = 0;
};

}  // namespace gap::inference
