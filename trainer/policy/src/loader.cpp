// Background batch assembly (see loader.hpp). Torch-free so that it compiles fast and can be
// tested and reused without libtorch.
#include "gap/trainer_policy/loader.hpp"

#include "gap/trainer/rho_labels.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <map>
#include <mutex>
#include <numeric>
#include <stdexcept>
#include <thread>

namespace gap::trainer_policy {
namespace {

constexpr int kS = trainer::kStateDim;
constexpr int kA = trainer::kActionDim;

// Counter-based randomness: a pure function of its inputs, so any thread can draw the
// numbers of any sample in any order and get the same result.
uint64_t mix(uint64_t x) noexcept {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}
uint64_t draw(uint64_t seed, uint64_t epoch, uint64_t pos, uint64_t stream) noexcept {
  return mix(mix(mix(mix(seed) ^ epoch) ^ pos) ^ stream);
}
double uniform01(uint64_t r) noexcept { return static_cast<double>(r >> 11) * (1.0 / 9007199254740992.0); }

// Physical floors of the normalisation scales: a dimension that barely varies in the
// demonstrations (the tool's sub-milliradian tilt, a constant target orientation) must not be
// amplified to unit scale, or its noise becomes a feature the policy steers by (a 1 mrad tilt
// moved the predicted chunk by centimetres). State: position 1 cm, theta 0.05 rad, gripper
// 0.05; action: position 1 cm, quaternion components 0.025 (~0.05 rad), gripper 0.05.
constexpr float kStateStdFloor[kS] = {0.01f, 0.01f, 0.01f, 0.05f, 0.05f, 0.05f, 0.05f};
constexpr float kActionStdFloor[kA] = {0.01f, 0.01f, 0.01f, 0.025f, 0.025f, 0.025f, 0.025f, 0.05f};

float floor_std(double v, float floor) { return std::max(static_cast<float>(std::sqrt(std::max(v, 0.0))), floor); }

}  // namespace

std::vector<int64_t> split_indices(const trainer::Dataset& ds, const std::string& split) {
  std::vector<int64_t> out;
  for (const auto& e : ds.episodes())
    if (e.split == split)
      for (int64_t i = 0; i < e.length; ++i) out.push_back(e.start + i);
  return out;
}

std::vector<float> expert_transition_rho(const trainer::Dataset& ds, int window) {
  std::vector<float> out(static_cast<size_t>(ds.num_samples()), 0.f);
  const int32_t* phase = ds.expert_phase();
  for (const auto& e : ds.episodes()) {
    const int len = static_cast<int>(e.length);
    for (const int k : trainer::expert_switches(phase + e.start, len)) {
      const int lo = std::max(0, k - window), hi = std::min(len - 1, k + window);
      for (int t = lo; t <= hi; ++t) out[static_cast<size_t>(e.start + t)] = 1.f;
    }
  }
  return out;
}

bool has_expert_switches(const trainer::Dataset& ds) {
  for (const auto& e : ds.episodes())
    if (!trainer::expert_switches(ds.expert_phase() + e.start, static_cast<int>(e.length)).empty()) return true;
  return false;
}

std::vector<float> gap_rho_values(const trainer::Dataset& ds, const GapOptions& g) {
  const auto n = static_cast<size_t>(ds.num_samples());
  switch (g.rho) {
    case GapRho::kExpert: return expert_transition_rho(ds, g.expert_window);
    case GapRho::kConstant: return std::vector<float>(n, static_cast<float>(g.rho_value));
    case GapRho::kLstm: break;
  }
  return std::vector<float>(ds.rho(), ds.rho() + n);
}

void normalize_state(const float* s, const ModelConfig& c, float* out) noexcept {
  for (int d = 0; d < kS; ++d) out[d] = (s[d] - c.state_mean[static_cast<size_t>(d)]) / c.state_std[static_cast<size_t>(d)];
}

namespace {
// Quaternions (w, x, y, z): a * b, and a * conj(b).
void quat_mul(const float* a, const float* b, float* o) noexcept {
  o[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  o[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  o[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  o[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}
void quat_mul_conj(const float* a, const float* b, float* o) noexcept {
  const float bc[4] = {b[0], -b[1], -b[2], -b[3]};
  quat_mul(a, bc, o);
}
constexpr float kIdentity[4] = {1.f, 0.f, 0.f, 0.f};

// Raw chunk -> un-normalised target in the model's frame.
void frame_target(const float* chunk, const float* s, const float* q, const ModelConfig& c, int L,
                  float* out) noexcept {
  const bool rel_pose = c.action_frame == ActionFrame::kRelativePose;
  const float* q_cur = q != nullptr ? q : kIdentity;
  for (int l = 0; l < L; ++l) {
    const float* a = chunk + l * kA;
    float* o = out + l * kA;
    for (int d = 0; d < 3; ++d) o[d] = c.action_frame == ActionFrame::kAbsolute ? a[d] : a[d] - s[d];
    float r[4] = {a[3], a[4], a[5], a[6]};
    // Relative pose: the rotation from the current orientation to the target, in the base
    // frame; near identity, so the sign reference is the identity.
    if (rel_pose) quat_mul_conj(a + 3, q_cur, r);
    const float* ref = rel_pose ? kIdentity : c.quat_ref.data();
    float dot = 0.f, n2 = 0.f;
    for (int d = 0; d < 4; ++d) {
      dot += r[d] * ref[d];
      n2 += r[d] * r[d];
    }
    const float sign = dot < 0.f ? -1.f : 1.f;
    const float inv = n2 > 0.f ? sign / std::sqrt(n2) : sign;
    for (int d = 0; d < 4; ++d) o[3 + d] = r[d] * inv;
    o[7] = a[7];
  }
}
}  // namespace

void to_target(const float* chunk, const float* s, const float* q, const ModelConfig& c, float* out) noexcept {
  frame_target(chunk, s, q, c, c.horizon, out);
  for (int l = 0; l < c.horizon; ++l)
    for (int d = 0; d < kA; ++d) {
      float& v = out[l * kA + d];
      v = (v - c.action_mean[static_cast<size_t>(d)]) / c.action_std[static_cast<size_t>(d)];
    }
}

void to_action(const float* target, const float* s, const float* q, const ModelConfig& c, float* out) noexcept {
  for (int l = 0; l < c.horizon; ++l) {
    const float* t = target + l * kA;
    float* o = out + l * kA;
    for (int d = 0; d < kA; ++d) o[d] = t[d] * c.action_std[static_cast<size_t>(d)] + c.action_mean[static_cast<size_t>(d)];
    if (c.action_frame != ActionFrame::kAbsolute)
      for (int d = 0; d < 3; ++d) o[d] += s[d];
    float n2 = 0.f;
    for (int d = 0; d < 4; ++d) n2 += o[3 + d] * o[3 + d];
    if (n2 > 0.f) {
      for (int d = 0; d < 4; ++d) o[3 + d] /= std::sqrt(n2);
    } else {
      o[3] = 1.f;
      o[4] = o[5] = o[6] = 0.f;
    }
    if (c.action_frame == ActionFrame::kRelativePose) {
      const float r[4] = {o[3], o[4], o[5], o[6]};
      quat_mul(r, q != nullptr ? q : kIdentity, o + 3);
      float m2 = 0.f;
      for (int d = 0; d < 4; ++d) m2 += o[3 + d] * o[3 + d];
      for (int d = 0; d < 4; ++d) o[3 + d] /= std::sqrt(m2);
    }
    o[7] = std::clamp(o[7], 0.f, 1.f);
    if (c.gripper_levels.size() == 2) {
      const float lo = c.gripper_levels[0], hi = c.gripper_levels[1];
      o[7] = o[7] < 0.5f * (lo + hi) ? lo : hi;
    }
  }
}

void fit_data_config(const trainer::Dataset& ds, const std::vector<int64_t>& train, ModelConfig& c) {
  if (train.empty()) throw std::runtime_error("policy: the dataset has no training samples");
  c.horizon = ds.horizon();
  c.cameras.clear();
  for (const auto& cam : ds.cameras()) c.cameras.push_back(cam.name);
  if (c.cameras.empty()) throw std::runtime_error("policy: the dataset has no camera");
  c.data_height = ds.cameras()[0].height;
  c.data_width = ds.cameras()[0].width;
  for (const auto& cam : ds.cameras())
    if (cam.height != c.data_height || cam.width != c.data_width)
      throw std::runtime_error("policy: cameras of different resolutions are not supported");
  const int L = c.horizon;
  if (c.action_frame == ActionFrame::kRelativePose && ds.ee_quat() == nullptr)
    throw std::runtime_error("policy: --action-frame relative_pose needs the current orientation per sample "
                             "(ee_quat.f32); rebuild the dataset with this version of gap-train dataset");
  // Reference quaternion: the first training target, so that the common orientation of a
  // task keeps one sign.
  const float* a0 = ds.action() + train[0] * L * kA;
  c.quat_ref.assign(a0 + 3, a0 + 7);
  float n = 0.f;
  for (float v : c.quat_ref) n += v * v;
  if (!(n > 0.f)) c.quat_ref = {1.f, 0.f, 0.f, 0.f};
  std::vector<double> s1(kS, 0.0), s2(kS, 0.0), a1(kA, 0.0), a2(kA, 0.0);
  c.action_mean.assign(kA, 0.f);
  c.action_std.assign(kA, 1.f);
  std::vector<float> tmp(static_cast<size_t>(L * kA));
  float g_lo = 1.f, g_hi = 0.f;
  for (int64_t i : train) {
    const float* s = ds.state() + i * kS;
    for (int d = 0; d < kS; ++d) {
      s1[static_cast<size_t>(d)] += s[d];
      s2[static_cast<size_t>(d)] += static_cast<double>(s[d]) * s[d];
    }
    frame_target(ds.action() + i * L * kA, s, ds.ee_quat() != nullptr ? ds.ee_quat() + i * 4 : nullptr, c, L,
                 tmp.data());
    for (int l = 0; l < L; ++l)
      for (int d = 0; d < kA; ++d) {
        const double v = tmp[static_cast<size_t>(l * kA + d)];
        a1[static_cast<size_t>(d)] += v;
        a2[static_cast<size_t>(d)] += v * v;
      }
    for (int l = 0; l < L; ++l) {
      g_lo = std::min(g_lo, tmp[static_cast<size_t>(l * kA + 7)]);
      g_hi = std::max(g_hi, tmp[static_cast<size_t>(l * kA + 7)]);
    }
  }
  // Two distinct levels (a binary demonstrator): snap outputs to them. A demonstrator with a
  // continuous gripper (teleoperation with an analogue trigger) keeps continuous outputs.
  c.gripper_levels.clear();
  if (g_hi - g_lo >= 0.2f) {
    bool binary = true;
    for (int64_t i : train) {
      const float* a = ds.action() + i * L * kA;
      for (int l = 0; l < L && binary; ++l) {
        const float g = a[l * kA + 7];
        binary = std::abs(g - g_lo) < 1e-3f || std::abs(g - g_hi) < 1e-3f;
      }
      if (!binary) break;
    }
    if (binary) c.gripper_levels = {g_lo, g_hi};
  }
  const double ns = static_cast<double>(train.size()), na = ns * L;
  c.state_mean.resize(kS);
  c.state_std.resize(kS);
  for (size_t d = 0; d < kS; ++d) {
    const double m = s1[d] / ns;
    c.state_mean[d] = static_cast<float>(m);
    c.state_std[d] = floor_std(s2[d] / ns - m * m, kStateStdFloor[d]);
  }
  for (size_t d = 0; d < kA; ++d) {
    const double m = a1[d] / na;
    c.action_mean[d] = static_cast<float>(m);
    c.action_std[d] = floor_std(a2[d] / na - m * m, kActionStdFloor[d]);
  }
}

namespace {
std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return "(" + s + ")";
}
}  // namespace

void check_dataset_matches(const trainer::Dataset& ds, const ModelConfig& c) {
  std::vector<std::string> cams;
  for (const auto& cam : ds.cameras()) cams.push_back(cam.name);
  if (cams != c.cameras)
    throw std::runtime_error(ds.dir() + ": the dataset's cameras " + joined(cams) + " differ from the policy's " +
                             joined(c.cameras));
  if (ds.horizon() != c.horizon)
    throw std::runtime_error(ds.dir() + ": the dataset's chunk length " + std::to_string(ds.horizon()) +
                             " differs from the policy's " + std::to_string(c.horizon));
  for (const auto& cam : ds.cameras())
    if (cam.width != ds.cameras()[0].width || cam.height != ds.cameras()[0].height)
      throw std::runtime_error(ds.dir() + ": cameras of different resolutions are not supported");
  if (c.action_frame == ActionFrame::kRelativePose && ds.ee_quat() == nullptr)
    throw std::runtime_error(ds.dir() + ": the policy's action frame relative_pose needs the dataset's ee_quat.f32");
}

void resize_rgb(const uint8_t* src, int src_h, int src_w, uint8_t* dst, int dst_h, int dst_w) {
  if (src_h == dst_h && src_w == dst_w) {
    std::memcpy(dst, src, static_cast<size_t>(src_h) * static_cast<size_t>(src_w) * 3);
    return;
  }
  const cv::Mat in(src_h, src_w, CV_8UC3, const_cast<uint8_t*>(src));
  cv::Mat out(dst_h, dst_w, CV_8UC3, dst);
  cv::resize(in, out, cv::Size(dst_w, dst_h), 0, 0, cv::INTER_AREA);
  if (out.data != dst) throw std::logic_error("resize_rgb reallocated");
}

struct BatchLoader::Impl {
  const trainer::Dataset& ds;
  std::vector<int64_t> indices;
  LoaderSpec spec;
  std::vector<int64_t> episode_start;  // per dataset sample
  std::vector<uint8_t> frames;         // [N][C][h][w][3] at network size, if resized
  const uint8_t* frame_base = nullptr; // frames or nullptr: read the dataset directly
  int C = 0, h = 0, w = 0, H = 0, L = 0;
  int local = 0;  // samples per rank
  int64_t n_batches = 0;
  const float* rho = nullptr;      // [N] spec.rho or the dataset's
  const float* ref_rho = nullptr;  // [N] spec.ref_rho or the dataset's

  // Epoch state, guarded by mu.
  std::mutex mu;
  std::condition_variable cv_ready, cv_space;
  std::vector<int64_t> order;
  int epoch = 0;
  uint64_t generation = 0;
  int64_t next_to_build = 0, next_to_take = 0;
  std::map<int64_t, HostBatch> ready;
  bool stopping = false;
  bool started = false;  // no epoch to build before the first start_epoch()
  std::vector<std::thread> workers;

  Impl(const trainer::Dataset& d, std::vector<int64_t> idx, LoaderSpec s)
      : ds(d), indices(std::move(idx)), spec(std::move(s)) {
    const ModelConfig& m = spec.model;
    C = static_cast<int>(m.cameras.size());
    h = m.image_height;
    w = m.image_width;
    H = m.history;
    L = m.horizon;
    if (spec.world_size < 1 || spec.rank < 0 || spec.rank >= spec.world_size ||
        spec.global_batch % spec.world_size != 0 || spec.global_batch < spec.world_size)
      throw std::invalid_argument("policy loader: batch " + std::to_string(spec.global_batch) +
                                  " does not split over " + std::to_string(spec.world_size) + " ranks");
    if (!spec.drop_last && spec.world_size != 1)
      throw std::invalid_argument("policy loader: partial batches need world_size 1");
    for (const auto* r : {&spec.rho, &spec.ref_rho})
      if (*r && static_cast<int64_t>((*r)->size()) != ds.num_samples())
        throw std::invalid_argument("policy loader: rho override has " + std::to_string((*r)->size()) +
                                    " values for " + std::to_string(ds.num_samples()) + " samples");
    rho = spec.rho ? spec.rho->data() : ds.rho();
    ref_rho = spec.ref_rho ? spec.ref_rho->data() : ds.rho();
    if (static_cast<int>(ds.cameras().size()) != C || ds.horizon() != L)
      throw std::invalid_argument("policy loader: dataset does not match the model config");
    local = spec.global_batch / spec.world_size;
    const auto n = static_cast<int64_t>(indices.size());
    n_batches = spec.drop_last ? n / spec.global_batch : (n + spec.global_batch - 1) / spec.global_batch;
    if (spec.max_batches > 0) n_batches = std::min(n_batches, spec.max_batches);
    episode_start.assign(static_cast<size_t>(ds.num_samples()), 0);
    for (const auto& e : ds.episodes())
      for (int64_t i = 0; i < e.length; ++i) episode_start[static_cast<size_t>(e.start + i)] = e.start;
    const int dh = m.data_height, dw = m.data_width;
    if (dh != h || dw != w) {
      // Resize every frame once (the set is small next to the epochs that read it).
      const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
      const auto N = static_cast<size_t>(ds.num_samples());
      frames.resize(N * static_cast<size_t>(C) * fs);
      const size_t src_fs = static_cast<size_t>(dh) * static_cast<size_t>(dw) * 3;
      const int nt = std::max(1, spec.threads);
      std::vector<std::thread> ts;
      for (int t = 0; t < nt; ++t)
        ts.emplace_back([&, t] {
          for (size_t i = static_cast<size_t>(t); i < N; i += static_cast<size_t>(nt))
            for (int c = 0; c < C; ++c)
              resize_rgb(ds.images(static_cast<size_t>(c)) + i * src_fs, dh, dw,
                         frames.data() + (i * static_cast<size_t>(C) + static_cast<size_t>(c)) * fs, h, w);
        });
      for (auto& t : ts) t.join();
      frame_base = frames.data();
    }
    for (int t = 0; t < spec.threads; ++t) workers.emplace_back([this] { work(); });
  }

  ~Impl() {
    {
      std::lock_guard<std::mutex> lk(mu);
      stopping = true;
    }
    cv_space.notify_all();
    cv_ready.notify_all();
    for (auto& t : workers) t.join();
  }

  const uint8_t* frame(int64_t i, int c) const {
    const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
    if (frame_base != nullptr)
      return frame_base + (static_cast<size_t>(i) * static_cast<size_t>(C) + static_cast<size_t>(c)) * fs;
    return ds.images(static_cast<size_t>(c)) + static_cast<size_t>(i) * fs;
  }

  void start(int e) {
    std::unique_lock<std::mutex> lk(mu);
    epoch = e;
    ++generation;
    order = indices;
    if (spec.shuffle) {
      // Fisher-Yates with counter-based draws (std::shuffle's algorithm is unspecified).
      for (size_t k = order.size(); k > 1; --k) {
        const uint64_t r = draw(spec.seed, static_cast<uint64_t>(e), k, 1);
        std::swap(order[k - 1], order[static_cast<size_t>(r % k)]);
      }
    }
    next_to_build = next_to_take = 0;
    ready.clear();
    started = true;
    cv_space.notify_all();
  }

  void build(int64_t b, int e, const std::vector<int64_t>& ord, HostBatch& out) const {
    const ModelConfig& m = spec.model;
    const int64_t g0 = b * spec.global_batch;
    const int64_t gsize = std::min<int64_t>(spec.global_batch, static_cast<int64_t>(ord.size()) - g0);
    const int64_t l0 = g0 + static_cast<int64_t>(spec.rank) * local;
    const int B = spec.drop_last ? local : static_cast<int>(gsize);
    out.size = B;
    out.batch_index = b;
    const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
    out.images.resize(static_cast<size_t>(B) * static_cast<size_t>(H * C) * fs);
    out.state.resize(static_cast<size_t>(B * H * kS));
    out.action.resize(static_cast<size_t>(B * L * kA));
    out.rho.resize(static_cast<size_t>(B));
    out.ref_rho.resize(static_cast<size_t>(B));
    out.keep.resize(static_cast<size_t>(B));
    out.index.resize(static_cast<size_t>(B));
    double rsum = 0.0;
    int64_t nhi = 0;
    for (int64_t k = 0; k < gsize; ++k) {
      const int64_t i = ord[static_cast<size_t>(g0 + k)];
      rsum += rho[i];
      nhi += ref_rho[i] > 0.5f ? 1 : 0;
    }
    out.global_rho_mean = gsize > 0 ? rsum / static_cast<double>(gsize) : 0.0;
    out.global_ref_hi = gsize > 0 ? static_cast<double>(nhi) / static_cast<double>(gsize) : 0.0;
    for (int k = 0; k < B; ++k) {
      const int64_t pos = l0 + k;  // position in the epoch: the key of all randomness
      const int64_t i = ord[static_cast<size_t>(pos)];
      out.index[static_cast<size_t>(k)] = i;
      out.rho[static_cast<size_t>(k)] = rho[i];
      out.ref_rho[static_cast<size_t>(k)] = ref_rho[i];
      out.keep[static_cast<size_t>(k)] =
          spec.mask && uniform01(draw(spec.seed, static_cast<uint64_t>(e), static_cast<uint64_t>(pos), 2)) < m.mask_prob ? 0.f : 1.f;
      const int64_t s0 = episode_start[static_cast<size_t>(i)];
      const float* st = ds.state() + i * kS;
      to_target(ds.action() + i * L * kA, st, ds.ee_quat() != nullptr ? ds.ee_quat() + i * 4 : nullptr, m,
                out.action.data() + static_cast<size_t>(k * L * kA));
      for (int t = 0; t < H; ++t) {
        const int64_t j = std::max(s0, i - (H - 1) + t);  // repeat the first frame at the start
        normalize_state(ds.state() + j * kS, m, out.state.data() + static_cast<size_t>((k * H + t) * kS));
      }
      for (int c = 0; c < C; ++c) {
        int dy = 0, dx = 0;
        if (spec.shift > 0) {
          const uint64_t r = draw(spec.seed, static_cast<uint64_t>(e), static_cast<uint64_t>(pos), 16 + static_cast<uint64_t>(c));
          const auto span = static_cast<uint64_t>(2 * spec.shift + 1);
          dy = static_cast<int>(r % span) - spec.shift;
          dx = static_cast<int>((r / span) % span) - spec.shift;
        }
        for (int t = 0; t < H; ++t) {
          const int64_t j = std::max(s0, i - (H - 1) + t);
          const uint8_t* src = frame(j, c);
          uint8_t* dst = out.images.data() + ((static_cast<size_t>(k) * static_cast<size_t>(H) + static_cast<size_t>(t)) * static_cast<size_t>(C) + static_cast<size_t>(c)) * fs;
          if (dy == 0 && dx == 0) {
            std::memcpy(dst, src, fs);
            continue;
          }
          // Random shift with replicated borders (DrQ): the same shift for all H frames of
          // a sample so that motion between frames is preserved.
          for (int y = 0; y < h; ++y) {
            const int sy = std::clamp(y + dy, 0, h - 1);
            for (int x = 0; x < w; ++x) {
              const int sx = std::clamp(x + dx, 0, w - 1);
              std::memcpy(dst + (static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x)) * 3,
                          src + (static_cast<size_t>(sy) * static_cast<size_t>(w) + static_cast<size_t>(sx)) * 3, 3);
            }
          }
        }
      }
    }
  }

  void work() {
    for (;;) {
      int64_t b = 0;
      int e = 0;
      uint64_t gen = 0;
      std::vector<int64_t> ord;
      {
        std::unique_lock<std::mutex> lk(mu);
        cv_space.wait(lk, [&] {
          return stopping ||
                 (started && next_to_build < n_batches && next_to_build < next_to_take + spec.prefetch);
        });
        if (stopping) return;
        b = next_to_build++;
        e = epoch;
        gen = generation;
        ord = order;  // a copy: start() may replace it while we build
      }
      HostBatch hb;
      build(b, e, ord, hb);
      {
        std::lock_guard<std::mutex> lk(mu);
        if (gen != generation) continue;  // epoch restarted meanwhile: drop it
        ready.emplace(b, std::move(hb));
      }
      cv_ready.notify_all();
    }
  }

  bool next(HostBatch& out) {
    if (spec.threads == 0) {
      if (next_to_take >= n_batches) return false;
      build(next_to_take++, epoch, order, out);
      return true;
    }
    std::unique_lock<std::mutex> lk(mu);
    if (next_to_take >= n_batches) return false;
    const int64_t b = next_to_take;
    cv_ready.wait(lk, [&] { return stopping || ready.count(b) > 0; });
    if (stopping) return false;
    out = std::move(ready[b]);
    ready.erase(b);
    ++next_to_take;
    cv_space.notify_all();
    return true;
  }
};

BatchLoader::BatchLoader(const trainer::Dataset& ds, std::vector<int64_t> indices, LoaderSpec spec)
    : impl_(std::make_unique<Impl>(ds, std::move(indices), std::move(spec))) {}
BatchLoader::~BatchLoader() = default;
int64_t BatchLoader::batches_per_epoch() const noexcept { return impl_->n_batches; }
int64_t BatchLoader::num_samples() const noexcept { return static_cast<int64_t>(impl_->indices.size()); }
void BatchLoader::start_epoch(int epoch) { impl_->start(epoch); }
bool BatchLoader::next(HostBatch& out) { return impl_->next(out); }

}  // namespace gap::trainer_policy
