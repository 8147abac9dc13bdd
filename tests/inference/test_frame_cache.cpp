// The frame cache of gap-infer's checkpoint policy (infer.frame_cache): chunks with the
// cache on are bit-identical to chunks with it off over several episodes, padded
// histories, a restarted history, a repeated frame and a jump back in time; each new
// observation is encoded once, nothing is reused across an episode start, and the cache
// stays bounded. Plus the Policy API underneath: unknown ids, ids reused for other frames.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>

#include "gap/common/channels.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/infer_node.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"
#include "gap/trainer_policy/policy.hpp"

using namespace gap::inference;
namespace fs = std::filesystem;
namespace tp = gap::trainer_policy;

namespace {

/// One synthetic checkpoint per preset for all test processes of this binary, rebuilt
/// whenever the binary is newer (ctest runs each case in its own process).
std::string checkpoint(const std::string& preset) {
  const fs::path dir = fs::path(GAP_BINARY_DIR) / "test-data" / "frame-cache";
  const fs::path ckpt = dir / (preset + ".ckpt");
  const fs::path self = fs::canonical("/proc/self/exe");
  std::error_code ec;
  if (fs::exists(ckpt, ec) && fs::last_write_time(ckpt, ec) > fs::last_write_time(self, ec)) return ckpt.string();
  const fs::path tmp = dir / ("build-" + preset + "-" + std::to_string(getpid()));
  SyntheticCheckpointOptions o;
  o.preset = preset;
  if (preset == "paper") {  // the weights do not matter here, only the network's shape
    o.batch = 2;
    o.max_steps_per_epoch = 1;
    o.episodes = 2;
    o.steps_per_episode = 12;
  }
  const std::string built = make_synthetic_checkpoint(tmp.string(), o);
  fs::rename(built, ckpt);  // atomic: a parallel process sees the old file or the new one
  fs::remove_all(tmp, ec);
  return ckpt.string();
}

/// Deterministic pseudo-random bytes per (camera, seed): every frame of the stream differs.
gap::image_t frame(size_t camera, int64_t utime, uint32_t seed) {
  gap::image_t img{};
  img.utime = utime;
  img.width = 128;
  img.height = 128;
  img.row_stride = 128 * 3;
  img.pixel_format = gap::image_t::FORMAT_RGB8;
  img.size = 128 * 128 * 3;
  img.data.resize(static_cast<size_t>(img.size));
  uint32_t x = seed * 2654435761u + static_cast<uint32_t>(camera) * 40503u + 1u;
  for (auto& b : img.data) {
    x = x * 1664525u + 1013904223u;
    b = static_cast<uint8_t>(x >> 24);
  }
  return img;
}

/// An InferNode on its own bus with a checkpoint backend, cache on or off.
struct Rig {
  gap::LcmNode node{"memq://"};
  std::unique_ptr<InferNode> infer;
  gap::QueuedSubscription<gap::action_chunk_t> chunks{node, gap::channels::kPolicyAction, 10000};
  gap::Publisher<gap::arm_state_t> states{node, gap::channels::kArmState};
  gap::Publisher<gap::episode_t> episodes{node, gap::channels::kEpisode};
  std::vector<std::unique_ptr<gap::Publisher<gap::image_t>>> cams;
  int H = 0;
  int C = 0;
  int64_t t = 0;
  uint32_t seed = 0;

  Rig(const std::string& ckpt, bool cache) {
    auto backends = load_checkpoint(ckpt, "cpu", 2);
    H = backends.policy->history();
    for (const auto& c : backends.policy->cameras())
      cams.push_back(std::make_unique<gap::Publisher<gap::image_t>>(node, camera_channel(c.name)));
    C = static_cast<int>(cams.size());
    InferConfig cfg;
    cfg.synchronous = true;
    cfg.threads = 2;
    cfg.frame_cache = cache;
    cfg.max_state_gap_ms = 1000;  // one ARM_STATE per tick here
    infer = std::make_unique<InferNode>(node, std::move(backends.policy), std::move(backends.phase), cfg);
  }
  BackendStats stats() const { return infer->policy().stats(); }
  void episode_start() {
    gap::episode_t e{};
    e.utime = t;
    e.event = gap::episode_t::EVENT_START;
    episodes.publish(&e);
    node.handle_pending();
  }
  /// One policy tick: new frames from the cameras in `which` (bit c: camera c), then ARM_STATE.
  void tick(unsigned which) {
    for (size_t c = 0; c < cams.size(); ++c)
      if (which & (1u << c)) {
        auto img = frame(c, t, ++seed);
        cams[c]->publish(&img);
      }
    node.handle_pending();
    gap::arm_state_t s{};
    s.utime = t;
    s.num_joints = 6;
    s.q.assign(6, 0.0);
    s.dq.assign(6, 0.0);
    s.tau.assign(6, 0.0);
    s.ee_position[0] = 0.3 + 0.002 * std::sin(1e-6 * static_cast<double>(t));
    s.ee_position[1] = 0.01 * std::cos(1e-6 * static_cast<double>(t));
    s.ee_position[2] = 0.35;
    s.ee_orientation[1] = 1.0;
    s.gripper = static_cast<double>((t / 700000) % 2);
    states.publish(&s);
    node.handle_pending();
    t += 100000;
  }
  std::vector<gap::action_chunk_t> take_chunks() {
    std::vector<gap::action_chunk_t> out;
    gap::action_chunk_t c{};
    while (chunks.pop_into(&c)) out.push_back(c);
    return out;
  }
};

/// The backend's counters across one call of `f` (named for the checks below).
using Marks = std::map<std::string, std::pair<BackendStats, BackendStats>>;

/// The same stream for every rig: three episodes with what makes caching hard.
void drive(Rig& r, Marks* marks) {
  const unsigned both = (1u << r.C) - 1, none = 0, all_but_first = both & ~1u;
  auto mark = [&](const std::string& name, unsigned which) {
    const BackendStats before = r.stats();
    r.tick(which);
    (*marks)[name] = {before, r.stats()};
  };
  r.t = 1000000;
  // Episode A: starts padded (history shorter than H), ...
  r.episode_start();
  mark("first_tick", both);
  for (int i = 1; i < 12; ++i) i == 8 ? mark("steady_tick", both) : r.tick(both);
  // ... the first camera at half rate: its frame is in two observations, ...
  for (int i = 12; i < 20; ++i) r.tick(i % 2 == 0 ? both : all_but_first);
  // ... no new frame: the observation repeats the previous tick's frames, then they go
  // stale and the history restarts in mid-episode (waits for H observations again).
  mark("repeated_frames", none);
  r.tick(none);
  r.tick(none);
  for (int i = 23; i < 32; ++i) r.tick(both);
  // Episode B: its first tick uses episode A's last frames (renumbered: not reused).
  r.episode_start();
  mark("episode_b_first_tick", none);
  for (int i = 0; i < 8; ++i) r.tick(both);
  // Episode C: time jumps back (a new session), the same frame bytes as episode A.
  r.t = 1000000;
  r.seed = 0;
  r.episode_start();
  for (int i = 0; i < 8; ++i) r.tick(both);
}

bool equal_chunks(const gap::action_chunk_t& a, const gap::action_chunk_t& b) {
  if (a.obs_utime != b.obs_utime || a.horizon != b.horizon || a.position.size() != b.position.size()) return false;
  for (size_t i = 0; i < a.position.size(); ++i) {
    // Bitwise, not ==: the comparison must not hide a sign of zero or a NaN.
    if (std::memcmp(a.position[i].data(), b.position[i].data(), 3 * sizeof(double)) != 0) return false;
    if (std::memcmp(a.orientation[i].data(), b.orientation[i].data(), 4 * sizeof(double)) != 0) return false;
    if (std::memcmp(&a.gripper[i], &b.gripper[i], sizeof(double)) != 0) return false;
  }
  return true;
}

void check_cache_is_transparent(const std::string& preset) {
  const std::string ckpt = checkpoint(preset);
  Rig on(ckpt, true), off(ckpt, false);
  Marks m_on, m_off;
  drive(on, &m_on);
  drive(off, &m_off);
  const auto a = on.take_chunks(), b = off.take_chunks();
  // Episode A: ticks 0-20 and 27-31; B: 9; C: 8.
  REQUIRE(a.size() == 43);
  REQUIRE(b.size() == a.size());
  size_t differ_from_previous = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    INFO("chunk " << i << " obs_utime " << a[i].obs_utime);
    CHECK(equal_chunks(a[i], b[i]));
    if (i > 0 && !equal_chunks(a[i], a[i - 1])) ++differ_from_previous;
  }
  CHECK(differ_from_previous > a.size() / 2);  // the stream really changes the policy's input

  const int64_t H = on.H, C = on.C;
  const auto delta = [](const std::pair<BackendStats, BackendStats>& p) {
    BackendStats d;
    d.encoder_calls = p.second.encoder_calls - p.first.encoder_calls;
    d.frames_encoded = p.second.frames_encoded - p.first.frames_encoded;
    d.frames_reused = p.second.frames_reused - p.first.frames_reused;
    return d;
  };
  // Off: every history step is encoded on every tick, C frames per call.
  const BackendStats s_off = off.stats();
  CHECK(s_off.encoder_calls == H * s_off.acts);
  CHECK(s_off.frames_reused == 0);
  CHECK(s_off.cached_frames == 0);
  // On: a padded first tick encodes its one observation once and repeats it.
  const BackendStats first = delta(m_on["first_tick"]);
  CHECK(first.encoder_calls == 1);
  CHECK(first.frames_encoded == C);
  CHECK(first.frames_reused == (H - 1) * C);
  // A full history: only the newest observation is new.
  const BackendStats steady = delta(m_on["steady_tick"]);
  CHECK(steady.encoder_calls == 1);
  CHECK(steady.frames_encoded == C);
  CHECK(steady.frames_reused == (H - 1) * C);
  // The same frames as the previous tick's: nothing to encode.
  const BackendStats repeated = delta(m_on["repeated_frames"]);
  CHECK(repeated.encoder_calls == 0);
  CHECK(repeated.frames_reused == H * C);
  // An episode start: the frames held before it are encoded again, not reused.
  CHECK(delta(m_on["episode_b_first_tick"]).encoder_calls == 1);
  const BackendStats s_on = on.stats();
  INFO("on: " << s_on.acts << " acts, " << s_on.encoder_calls << " encoder calls, " << s_on.frames_reused
              << " frames reused; off: " << s_off.acts << " acts, " << s_off.encoder_calls << " encoder calls");
  CHECK(s_on.acts == s_off.acts);
  CHECK(s_on.encoder_calls * 3 < s_off.encoder_calls);
  CHECK(s_on.id_conflicts == 0);  // episode C repeats A's bytes under new ids: misses, not conflicts
  CHECK(s_on.cached_frames <= H * C);
}

/// A Policy observation of H states at the dataset's resolution, frame ids from `first_id`
/// (0: unknown) and contents from `seed` on.
tp::Observation policy_observation(const tp::Policy& p, uint32_t seed, uint64_t first_id) {
  const auto& c = p.config();
  tp::Observation o;
  o.width = c.data_width;
  o.height = c.data_height;
  o.images.resize(c.cameras.size());
  o.frame_ids.resize(c.cameras.size());
  for (int i = 0; i < c.history; ++i) {
    o.states.push_back({0.3f + 0.01f * static_cast<float>(seed + static_cast<uint32_t>(i)), 0.f, 0.35f, 3.1f, 0.f, 0.f, 1.f});
    for (size_t k = 0; k < c.cameras.size(); ++k) {
      const auto img = frame(k, 0, seed + static_cast<uint32_t>(i));
      std::vector<uint8_t> f(static_cast<size_t>(o.width) * static_cast<size_t>(o.height) * 3);
      for (size_t b = 0; b < f.size(); ++b) f[b] = img.data[b % img.data.size()];
      o.images[k].push_back(std::move(f));
      o.frame_ids[k].push_back(first_id == 0 ? 0 : first_id + static_cast<uint64_t>(i) * c.cameras.size() + k);
    }
  }
  return o;
}

}  // namespace

TEST_CASE("frame cache on and off give bit-identical chunks (cpu-small)", "[infer][frame_cache]") {
  check_cache_is_transparent("cpu-small");
}

TEST_CASE("frame cache on and off give bit-identical chunks (paper)", "[infer][frame_cache][paper]") {
  check_cache_is_transparent("paper");
}

TEST_CASE("Policy frame cache: unknown ids, reused ids, bounded, off", "[infer][frame_cache][policy]") {
  const std::string ckpt = checkpoint("cpu-small");
  tp::Policy on = tp::Policy::load(ckpt, "cpu", 2);
  tp::Policy off = tp::Policy::load(ckpt, "cpu", 2);
  off.set_frame_cache(false);
  REQUIRE(on.frame_cache());
  REQUIRE_FALSE(off.frame_cache());
  const int H = on.config().history;
  const auto C = static_cast<int64_t>(on.config().cameras.size());

  // A sliding history: one new observation per act, the oldest dropped.
  tp::Observation obs = policy_observation(on, 1, 1000);
  CHECK(on.act(obs).actions == off.act(obs).actions);
  CHECK(on.frame_cache_stats().encoder_calls == H);
  uint64_t next_id = 5000;
  for (int i = 0; i < 200; ++i) {
    const tp::Observation newest = policy_observation(on, 100 + static_cast<uint32_t>(i), next_id);
    next_id += static_cast<uint64_t>(H * C);
    obs.states.erase(obs.states.begin());
    obs.states.push_back(newest.states.back());
    for (size_t k = 0; k < obs.images.size(); ++k) {
      obs.images[k].erase(obs.images[k].begin());
      obs.images[k].push_back(newest.images[k].back());
      obs.frame_ids[k].erase(obs.frame_ids[k].begin());
      obs.frame_ids[k].push_back(newest.frame_ids[k].back());
    }
    const auto before = on.frame_cache_stats();
    const tp::ActionChunk a = on.act(obs);
    const auto after = on.frame_cache_stats();
    CHECK(after.encoder_calls - before.encoder_calls == 1);
    CHECK(after.cached_frames <= H * C);  // bounded: the last history only
    if (i % 20 == 0) CHECK(a.actions == off.act(obs).actions);
  }
  CHECK(on.frame_cache_stats().cached_frames == H * C);

  // An id that comes back with other bytes is not a hit (and is counted).
  tp::Observation changed = obs;
  changed.images[0][static_cast<size_t>(H - 2)][17] ^= 0x40;
  const auto c0 = on.frame_cache_stats();
  CHECK(on.act(changed).actions == off.act(changed).actions);
  const auto c1 = on.frame_cache_stats();
  CHECK(c1.id_conflicts > c0.id_conflicts);
  CHECK(c1.encoder_calls - c0.encoder_calls == 1);

  // Unknown ids (0) are encoded every time and never kept.
  const tp::Observation unknown = policy_observation(on, 7, 0);
  const auto u0 = on.frame_cache_stats();
  const tp::ActionChunk u = on.act(unknown);
  CHECK(on.act(unknown).actions == u.actions);
  const auto u1 = on.frame_cache_stats();
  CHECK(u1.encoder_calls - u0.encoder_calls == 2 * H);
  CHECK(u1.frames_reused == u0.frames_reused);
  CHECK(u1.cached_frames == 0);
  CHECK(u.actions == off.act(unknown).actions);

  // Without ids act() is the training forward (all frames in one batch): the same network,
  // equal to the step-by-step encoding up to float rounding (batch shapes differ).
  tp::Observation plain = obs;
  plain.frame_ids.clear();
  const tp::ActionChunk x = on.act(plain), y = on.act(obs);
  REQUIRE(x.actions.size() == y.actions.size());
  for (size_t i = 0; i < x.actions.size(); ++i) CHECK(x.actions[i] == Approx(y.actions[i]).margin(1e-4));

  // Malformed ids are rejected; off drops the stored tokens.
  tp::Observation bad = obs;
  bad.frame_ids[0].pop_back();
  CHECK_THROWS_AS(on.act(bad), std::invalid_argument);
  bad.frame_ids.pop_back();
  CHECK_THROWS_AS(on.act(bad), std::invalid_argument);
  REQUIRE(on.frame_cache_stats().cached_frames > 0);
  on.set_frame_cache(false);
  CHECK(on.frame_cache_stats().cached_frames == 0);
}
