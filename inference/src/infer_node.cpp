#include "gap/inference/infer_node.hpp"

#include <gap/action_chunk_t.hpp>
#include <gap/phase_t.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>

#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/common/stats.hpp"

namespace gap::inference {

void InferConfig::bind(gap::ConfigSchema& s) {
  s.add("infer.checkpoint", &checkpoint, {}, "checkpoint written by gap-train policy");
  s.add("infer.rate_hz", &rate_hz, 0.5, 100.0, "policy ticks per second of ARM_STATE time");
  s.add("infer.threads", &threads, 1, 64, "intra-op threads of the model");
  s.add("infer.device", &device, {"cpu", "cuda"}, "where the model runs");
  s.add("infer.synchronous", &synchronous, "run the policy inside the tick (in-process lockstep)");
  s.add("infer.max_image_age_ms", &max_image_age_ms, 1.0, 10000.0, "older camera frames make a tick stale");
  s.add("infer.max_result_age_ms", &max_result_age_ms, 1.0, 10000.0,
        "asynchronous results older than this (ARM_STATE time) are dropped");
  s.add("infer.max_state_gap_ms", &max_state_gap_ms, 1.0, 10000.0, "a larger ARM_STATE gap restarts the history");
  s.add("infer.warmup_runs", &warmup_runs, 0, 100, "policy runs on a dummy input before the first chunk");
  s.add("infer.frame_cache", &frame_cache,
        "encode each observation's frames once and reuse their tokens in later ticks (chunks are bit-identical)");
  s.add("infer.status_rate_hz", &status_rate_hz, 0.1, 100.0, "INFER_STATUS rate");
  s.add("infer.action_channel", &action_channel, {}, "channel of the published chunks (POLICY_ACTION)");
}

namespace {

/// Frame ids, unique in the process: nodes that share one backend (gap-eval's rollouts) or
/// follow each other never hand it the same id for different frames.
uint64_t next_frame_id() {
  static std::atomic<uint64_t> next{1};
  return next.fetch_add(1, std::memory_order_relaxed);
}

/// The newest two frames of one camera: a tick uses the newest frame not newer than itself.
struct CameraSlot {
  CameraInput input;
  std::unique_ptr<gap::LatestSubscription<gap::image_t>> sub;
  gap::image_t newest{};
  gap::image_t previous{};
  uint64_t newest_id = 0, previous_id = 0;
  bool has_newest = false;
  bool has_previous = false;
};

bool finite_step(const ChunkStep& s) {
  for (double v : s.position)
    if (!std::isfinite(v)) return false;
  for (double v : s.orientation)
    if (!std::isfinite(v)) return false;
  return std::isfinite(s.gripper);
}

}  // namespace

struct InferNode::Impl {
  gap::LcmNode& node;
  InferConfig config;
  std::unique_ptr<PolicyBackend> policy;
  std::unique_ptr<PhaseEstimator> phase;
  int H = 0;
  int L = 0;
  gap::LatestSubscription<gap::arm_state_t> state_sub;
  gap::LatestSubscription<gap::episode_t> episode_sub;
  std::vector<CameraSlot> cameras;
  gap::Publisher<gap::action_chunk_t> action_pub;
  gap::Publisher<gap::phase_t> phase_pub;
  gap::Publisher<gap::infer_status_t> status_pub;
  gap::trainer::ProprioTracker tracker;
  std::vector<Observation> ring;  // H observations, ring buffer
  int ring_count = 0;
  int ring_head = 0;              // index of the oldest
  // Training pads an episode's first ticks by repeating its first sample (the loader), so a
  // history that starts with an episode's first observation acts from that tick on, padded
  // the same way. `pad_history`: the current history did start there (an EPISODE start or
  // reset(), and no observation of the episode was lost since). `episode_observed`: an
  // observation of this episode entered a history.
  bool pad_history = false;
  bool episode_observed = false;
  int64_t period_us = 100000;
  int64_t next_tick_utime = INT64_MIN;
  int64_t prev_tick_utime = INT64_MIN;  // the last tick's utime in this history (PHASE lag)
  int64_t last_state_utime = INT64_MIN;
  int64_t next_status_utime = INT64_MIN;
  int64_t last_status_mono = 0;
  int64_t session = 0;
  gap::infer_status_t status{};
  gap::DurationStats latency_ms;
  uint64_t invalid_states = 0;
  uint64_t nonfinite_chunks = 0;
  uint64_t invalid_frames = 0;

  // Asynchronous worker.
  std::thread worker;
  std::mutex mutex;
  std::condition_variable cv;
  bool stop = false;
  bool job_pending = false;   // a job waits for or runs in the worker
  bool result_ready = false;
  std::vector<Observation> job;
  int64_t job_utime = 0;
  int64_t job_receive_mono = 0;
  std::vector<ChunkStep> result;
  bool result_ok = false;

  Impl(gap::LcmNode& n, std::unique_ptr<PolicyBackend> p, std::unique_ptr<PhaseEstimator> ph, const InferConfig& c)
      : node(n),
        config(c),
        policy(std::move(p)),
        phase(std::move(ph)),
        state_sub(n, gap::channels::kArmState),
        episode_sub(n, gap::channels::kEpisode),
        action_pub(n, c.action_channel),
        phase_pub(n, gap::channels::kPhase),
        status_pub(n, gap::channels::kInferStatus) {
    if (!policy) throw std::invalid_argument("InferNode: no policy");
    H = policy->history();
    L = policy->horizon();
    if (H < 1 || L < 1) throw std::invalid_argument("InferNode: policy history and horizon must be >= 1");
    period_us = static_cast<int64_t>(std::llround(1e6 / config.rate_hz));
    std::random_device rd;
    session = (static_cast<int64_t>(rd()) << 31) ^ rd() ^ gap::wall_us();
    status.model_id = policy->model_id();
    status.device = policy->device();
    for (const auto& cam : policy->cameras()) {
      CameraSlot slot;
      slot.input = cam;
      slot.sub = std::make_unique<gap::LatestSubscription<gap::image_t>>(n, camera_channel(cam.name));
      cameras.push_back(std::move(slot));
    }
    for (size_t i = 0; i < cameras.size(); ++i)
      cameras[i].sub->on_message([this, i](const gap::image_t& img) { on_image(i, img); });
    ring.resize(static_cast<size_t>(H));
    for (auto& o : ring) {
      o.images.resize(cameras.size());
      o.frame_ids.resize(cameras.size());
    }
    policy->set_frame_cache(config.frame_cache);
    state_sub.on_message([this](const gap::arm_state_t& s) { on_state(s); });
    episode_sub.on_message([this](const gap::episode_t& e) {
      if (e.event == gap::episode_t::EVENT_START) reset();
    });
    warm_up();
    if (!config.synchronous) worker = std::thread([this] { work(); });
  }

  ~Impl() {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    cv.notify_all();
    if (worker.joinable()) worker.join();
  }

  void warm_up() {
    std::vector<Observation> dummy(static_cast<size_t>(H));
    for (auto& o : dummy) {
      o.images.resize(cameras.size());
      for (size_t c = 0; c < cameras.size(); ++c)
        o.images[c].assign(static_cast<size_t>(cameras[c].input.width) * cameras[c].input.height * 3, 128);
    }
    std::vector<const Observation*> ptrs;
    for (auto& o : dummy) ptrs.push_back(&o);
    std::vector<ChunkStep> out;
    for (int i = 0; i < config.warmup_runs; ++i) policy->act(ptrs, &out);
  }

  void on_image(size_t i, const gap::image_t& img) {
    CameraSlot& slot = cameras[i];
    if (slot.has_newest) {
      std::swap(slot.previous, slot.newest);
      slot.previous_id = slot.newest_id;
      slot.has_previous = true;
    }
    slot.newest = img;
    slot.newest_id = next_frame_id();
    slot.has_newest = true;
  }

  /// The history starts again. Once the episode's first observation was taken, the new
  /// history waits for H observations of its own: training never pads in mid-episode.
  void restart_history() {
    ring_count = 0;
    ring_head = 0;
    if (episode_observed) pad_history = false;
  }

  /// Everything restarts (tracker, phase, tick grid) for a stream the node cannot span: a
  /// jump back in time or an ARM_STATE gap. Not an episode start by itself: the history is
  /// padded only if no observation was taken since the last episode start (the EPISODE
  /// start that precedes the new episode's first state, or reset()).
  void restart_stream() {
    restart_history();
    // The frames held now count as new ones: nothing computed before is reused after it.
    for (auto& slot : cameras) {
      slot.newest_id = next_frame_id();
      slot.previous_id = next_frame_id();
    }
    prev_tick_utime = INT64_MIN;
    tracker.reset();
    if (phase) phase->reset();
    next_tick_utime = INT64_MIN;
  }

  /// A new episode (EPISODE start, reset()): its first tick is the next ARM_STATE, and its
  /// history is padded from its first observation on, as in training.
  void reset() {
    episode_observed = false;
    restart_stream();
    pad_history = true;
  }

  /// The frame of camera i for a tick at `utime` and its id, or nullptr.
  const gap::image_t* frame_for(CameraSlot& slot, int64_t utime, uint64_t* id) {
    if (slot.has_newest && slot.newest.utime <= utime) {
      *id = slot.newest_id;
      return &slot.newest;
    }
    if (slot.has_previous && slot.previous.utime <= utime) {
      *id = slot.previous_id;
      return &slot.previous;
    }
    return nullptr;
  }

  void on_state(const gap::arm_state_t& s) {
    const int64_t receive_mono = gap::monotonic_us();
    if (!gap::trainer::ProprioTracker::valid_pose(s.ee_position, s.ee_orientation, s.gripper)) {
      ++invalid_states;
      return;
    }
    if (last_state_utime != INT64_MIN &&
        (s.utime < last_state_utime ||
         s.utime - last_state_utime > static_cast<int64_t>(config.max_state_gap_ms * 1000.0))) {
      restart_stream();  // time went backwards (a new session) or a gap: never span it
    }
    last_state_utime = s.utime;
    if (next_status_utime == INT64_MIN || s.utime >= next_status_utime) {
      next_status_utime = s.utime + static_cast<int64_t>(1e6 / config.status_rate_hz);
      publish_status(s.utime);
    }
    if (next_tick_utime != INT64_MIN && s.utime < next_tick_utime) return;
    next_tick_utime = (next_tick_utime == INT64_MIN ? s.utime : next_tick_utime) + period_us;
    if (next_tick_utime <= s.utime) next_tick_utime = s.utime + period_us;
    tick(s, receive_mono);
  }

  void tick(const gap::arm_state_t& s, int64_t receive_mono) {
    ++status.ticks;
    // The next free slot, or the oldest once the history is full.
    Observation& obs = ring[static_cast<size_t>((ring_head + ring_count) % H)];
    for (size_t c = 0; c < cameras.size(); ++c) {
      CameraSlot& slot = cameras[c];
      uint64_t id = 0;
      const gap::image_t* frame = frame_for(slot, s.utime, &id);
      if (frame == nullptr) {
        ++status.skipped_missing;
        restart_history();
        return;
      }
      if (s.utime - frame->utime > static_cast<int64_t>(config.max_image_age_ms * 1000.0)) {
        ++status.skipped_stale;
        restart_history();
        return;
      }
      if (!image_to_rgb(*frame, slot.input.width, slot.input.height, &obs.images[c])) {
        ++invalid_frames;
        ++status.skipped_missing;
        restart_history();
        return;
      }
      obs.frame_ids[c] = id;
    }
    obs.utime = s.utime;
    for (int i = 0; i < 3; ++i) obs.ee_position[static_cast<size_t>(i)] = s.ee_position[i];
    for (int i = 0; i < 4; ++i) obs.ee_orientation[static_cast<size_t>(i)] = s.ee_orientation[i];
    obs.gripper = s.gripper;
    obs.state = tracker.update(s.ee_position, s.ee_orientation, s.gripper);
    if (ring_count < H) ++ring_count;
    else ring_head = (ring_head + 1) % H;
    episode_observed = true;

    if (phase) {
      const double rho = phase->update(obs.state);
      // With lag 1 the estimate belongs to the previous tick (none on an episode's first).
      const int64_t rho_utime = phase->lag() == 0 ? s.utime : prev_tick_utime;
      if (rho_utime != INT64_MIN) {
        status.rho = rho;
        gap::phase_t msg{};
        msg.utime = s.utime;
        msg.obs_utime = rho_utime;
        msg.rho = std::isfinite(rho) ? std::min(1.0, std::max(0.0, rho)) : 0.0;
        msg.model_id = phase->model_id();
        phase_pub.publish(&msg);
      }
    }
    prev_tick_utime = s.utime;
    if (ring_count < H && !pad_history) return;  // history still filling (restarted in mid-episode)

    if (config.synchronous) {
      std::vector<const Observation*> ptrs;
      history_pointers(&ptrs);
      std::vector<ChunkStep> steps;
      const bool ok = policy->act(ptrs, &steps);
      publish_chunk(ok, steps, s.utime, receive_mono, s.utime);
      return;
    }
    std::unique_lock<std::mutex> lock(mutex);
    if (job_pending || result_ready) {
      ++status.skipped_overrun;  // never queue: the next tick brings fresher data
      return;
    }
    job.resize(static_cast<size_t>(H));
    for (int i = 0; i < H; ++i) job[static_cast<size_t>(i)] = ring[history_slot(i)];
    job_utime = s.utime;
    job_receive_mono = receive_mono;
    job_pending = true;
    lock.unlock();
    cv.notify_one();
  }

  /// Ring slot of history step i (0 = oldest, H - 1 = newest). A short history repeats its
  /// oldest observation in front, exactly as the loader pads an episode's first samples
  /// (step i of sample k is sample max(first, k - (H - 1) + i)).
  size_t history_slot(int i) const {
    const int k = std::max(0, ring_count - H + i);
    return static_cast<size_t>((ring_head + k) % H);
  }

  void history_pointers(std::vector<const Observation*>* out) const {
    out->clear();
    for (int i = 0; i < H; ++i) out->push_back(&ring[history_slot(i)]);
  }

  void work() {
    std::vector<const Observation*> ptrs;
    std::vector<ChunkStep> steps;
    for (;;) {
      std::unique_lock<std::mutex> lock(mutex);
      cv.wait(lock, [&] { return stop || (job_pending && !result_ready); });
      if (stop) return;
      ptrs.clear();
      for (auto& o : job) ptrs.push_back(&o);
      lock.unlock();
      const bool ok = policy->act(ptrs, &steps);  // the job is not touched while pending
      lock.lock();
      result = steps;
      result_ok = ok;
      result_ready = true;
    }
  }

  void publish_chunk(bool ok, const std::vector<ChunkStep>& steps, int64_t obs_utime, int64_t receive_mono,
                     int64_t now_state_utime) {
    if (!ok || static_cast<int>(steps.size()) != L) {
      ++nonfinite_chunks;
      return;
    }
    for (const auto& st : steps)
      if (!finite_step(st)) {
        ++nonfinite_chunks;
        return;
      }
    if (now_state_utime - obs_utime > static_cast<int64_t>(config.max_result_age_ms * 1000.0)) {
      ++status.skipped_stale;  // too late to be useful: the servo's expiry takes over
      return;
    }
    gap::action_chunk_t msg{};
    msg.utime = now_state_utime;
    msg.obs_utime = obs_utime;
    msg.session = session;
    msg.source = "policy:" + policy->model_id();
    msg.dt = policy->dt();
    msg.horizon = L;
    msg.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
    msg.position.assign(static_cast<size_t>(L), std::vector<double>(3));
    msg.orientation.assign(static_cast<size_t>(L), std::vector<double>(4));
    msg.gripper.resize(static_cast<size_t>(L));
    msg.num_joints = 0;
    msg.joint_q.assign(static_cast<size_t>(L), std::vector<double>());
    for (int i = 0; i < L; ++i) {
      const ChunkStep& st = steps[static_cast<size_t>(i)];
      double norm = 0.0;
      for (double v : st.orientation) norm += v * v;
      norm = std::sqrt(norm);
      if (norm < 1e-6) {
        ++nonfinite_chunks;
        return;
      }
      for (int k = 0; k < 3; ++k) msg.position[static_cast<size_t>(i)][static_cast<size_t>(k)] = st.position[static_cast<size_t>(k)];
      for (int k = 0; k < 4; ++k) msg.orientation[static_cast<size_t>(i)][static_cast<size_t>(k)] = st.orientation[static_cast<size_t>(k)] / norm;
      msg.gripper[static_cast<size_t>(i)] = std::min(1.0, std::max(0.0, st.gripper));
    }
    action_pub.publish(&msg);
    ++status.published;
    latency_ms.add(static_cast<double>(gap::monotonic_us() - receive_mono));  // [us]
  }

  void poll(int64_t now_mono) {
    if (!config.synchronous) {
      std::unique_lock<std::mutex> lock(mutex);
      if (result_ready) {
        std::vector<ChunkStep> steps = result;
        const bool ok = result_ok;
        const int64_t utime = job_utime, receive = job_receive_mono;
        result_ready = false;
        job_pending = false;
        lock.unlock();
        publish_chunk(ok, steps, utime, receive, last_state_utime);
      }
    }
    // Keep INFER_STATUS alive when no ARM_STATE arrives (the stack is down or paused).
    if (now_mono - last_status_mono > 1000000) publish_status(last_state_utime == INT64_MIN ? 0 : last_state_utime);
  }

  void publish_status(int64_t utime) {
    status.utime = utime;
    uint64_t failures = state_sub.counters().decode_failures + episode_sub.counters().decode_failures +
                        invalid_states + invalid_frames;
    for (const auto& c : cameras) failures += c.sub->counters().decode_failures;
    status.decode_failures = static_cast<int64_t>(failures);
    // latency_ms holds microseconds (DurationStats buckets are tuned for us).
    status.latency_ms_mean = latency_ms.mean() / 1000.0;
    status.latency_ms_p99 = latency_ms.percentile(0.99) / 1000.0;
    status.latency_ms_max = latency_ms.max() / 1000.0;
    latency_ms.reset();
    status_pub.publish(&status);
    last_status_mono = gap::monotonic_us();
  }
};

InferNode::InferNode(gap::LcmNode& node, std::unique_ptr<PolicyBackend> policy, std::unique_ptr<PhaseEstimator> phase,
                     const InferConfig& config)
    : impl_(std::make_unique<Impl>(node, std::move(policy), std::move(phase), config)) {}
InferNode::~InferNode() = default;
void InferNode::poll(int64_t now_monotonic_us) { impl_->poll(now_monotonic_us); }
void InferNode::reset() { impl_->reset(); }
const gap::infer_status_t& InferNode::status() const noexcept { return impl_->status; }
const PolicyBackend& InferNode::policy() const noexcept { return *impl_->policy; }

}  // namespace gap::inference
