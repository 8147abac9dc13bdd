#pragma once
/// @file infer_node.hpp
/// gap-infer as an in-process node. Driven by ARM_STATE time: every 1/rate_hz of ARM_STATE
/// utime it takes an observation: that ARM_STATE and, per camera, the newest frame with
/// utime <= the state's that was received before it (the rule the dataset builder applies by
/// log order, docs/dataset-format.md "Alignment"), appends it to the H-observation history,
/// runs the policy and publishes a POLICY_ACTION chunk stamped with the observation's utime,
/// plus PHASE (online rho) and INFER_STATUS.
///
/// - Episode start (an EPISODE start event or reset()): the next ARM_STATE is the episode's
///   first tick, and the policy acts from it with the history padded as training pads it
///   (the oldest observation repeated in front: step i of the k-th observation is
///   observation max(0, k - (H - 1) + i)), so the backend always gets H observations.
/// - A tick whose inputs are missing or stale publishes nothing and is counted (the servo's
///   command expiry takes over); the history restarts so that it never spans a gap, and so
///   does it on an ARM_STATE gap or a jump back in time. A history restarted after the
///   episode's first observation waits for H observations (no padding in mid-episode: the
///   policy never saw that in training); before it (say the first frame came late) it is
///   still the episode's first history and is padded.
/// - Asynchronous mode (the live process): inference runs in a worker thread; a tick that
///   comes while the worker is busy is skipped (never queued), and a result that is older
///   than max_result_age_ms of ARM_STATE time when it is ready is dropped: never a stale chunk.
/// - Synchronous mode (in-process lockstep evaluation): inference runs inside the tick, so
///   simulated time does not advance while the policy thinks.
/// - Nothing published is NaN: a chunk with a non-finite value is dropped and counted.
/// - Every received image message gets a process-wide id (Observation::frame_ids), and the
///   frames held at an episode start are renumbered, so a backend can cache per-frame work
///   (infer.frame_cache) and never carries it across episodes.

#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <gap/infer_status_t.hpp>

#include <memory>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/inference/policy_backend.hpp"

namespace gap::inference {

struct InferConfig {
  std::string checkpoint;          ///< infer.checkpoint: file written by gap-train policy
  double rate_hz = 10.0;           ///< infer.rate_hz: policy ticks per second of ARM_STATE time
  int threads = 2;                 ///< infer.threads: intra-op threads of the model
  std::string device = "cpu";      ///< infer.device: "cpu" | "cuda"
  bool synchronous = false;        ///< infer.synchronous: run the policy inside the tick
  double max_image_age_ms = 250.0; ///< infer.max_image_age_ms: older frames make a tick stale
  double max_result_age_ms = 150.0;///< infer.max_result_age_ms: older results are dropped (async)
  double max_state_gap_ms = 50.0;  ///< infer.max_state_gap_ms: a larger ARM_STATE gap restarts the history
  int warmup_runs = 2;             ///< infer.warmup_runs: policy runs on a dummy input before the first chunk
  bool frame_cache = true;         ///< infer.frame_cache: encode each observation's frames once, reuse their tokens
  double status_rate_hz = 10.0;    ///< infer.status_rate_hz
  std::string action_channel = "POLICY_ACTION";  ///< infer.action_channel: where chunks go
  void bind(gap::ConfigSchema& schema);
};

class InferNode {
 public:
  /// `phase` may be null (no PHASE published). Subscribes ARM_STATE, EPISODE and the cameras
  /// the policy needs; runs the warm-up.
  /// @throws std::invalid_argument on an unusable backend (H or L < 1, no cameras are fine).
  InferNode(gap::LcmNode& node, std::unique_ptr<PolicyBackend> policy,
            std::unique_ptr<PhaseEstimator> phase, const InferConfig& config);
  ~InferNode();
  InferNode(const InferNode&) = delete;
  InferNode& operator=(const InferNode&) = delete;

  /// Publishes a finished asynchronous result (if any) and the status when due. Call after
  /// each node.handle_for() in the live loop; harmless in synchronous mode.
  void poll(int64_t now_monotonic_us);
  /// A new episode: forget the history, the proprioception tracker and the phase state; the
  /// next ARM_STATE is a tick and the history is padded from it. EPISODE start events do this too.
  void reset();
  const gap::infer_status_t& status() const noexcept;
  const PolicyBackend& policy() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Convert an image_t into height x width x 3 RGB at the requested size (rgb8, bgr8, mono8,
/// jpeg, png). Returns false, leaving `out` unspecified, for malformed or undecodable frames.
bool image_to_rgb(const gap::image_t& image, int width, int height, std::vector<uint8_t>* out);

/// LCM channel of a camera name: "wrist" -> "CAMERA_WRIST".
std::string camera_channel(const std::string& camera_name);

}  // namespace gap::inference
