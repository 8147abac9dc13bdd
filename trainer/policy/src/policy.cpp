// Inference from a checkpoint (policy.hpp).
#include "gap/trainer_policy/policy.hpp"

#include <stdexcept>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "model.hpp"

namespace gap::trainer_policy {

namespace {

/// The tokens of one observation's C frames, computed together in one encoder call.
struct CachedObservation {
  std::vector<uint64_t> ids;                  // per camera, all nonzero
  std::vector<std::vector<uint8_t>> frames;   // the frames as given, compared on every hit
  torch::Tensor tokens;                       // [C][d]
};

}  // namespace

struct Policy::Impl {
  ModelConfig cfg;
  std::string phases, phase_model;
  torch::Device dev{torch::kCPU};
  PolicyNet net{nullptr};
  // The observations of the last act() with frame ids (at most H): the unit is one
  // observation's C frames because that is the encoder batch, and the same frames in the
  // same batch shape give the same bits, which keeps cached and uncached chunks identical.
  bool cache_on = true;
  std::vector<CachedObservation> cache;
  FrameCacheStats stats;

  torch::Tensor history_tokens(const Observation& obs);
};

Policy::Policy() : impl_(std::make_unique<Impl>()) {}
Policy::Policy(Policy&&) noexcept = default;
Policy& Policy::operator=(Policy&&) noexcept = default;
Policy::~Policy() = default;

Policy Policy::load(const std::string& path, const std::string& device, int threads) {
  if (threads > 0) set_compute_threads(threads);
  Policy p;
  Impl& m = *p.impl_;
  torch::serialize::InputArchive ar;
  try {
    ar.load_from(path);
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot load policy " + path + ": " + e.what());
  }
  auto str = [&](const char* key) {
    c10::IValue v;
    ar.read(key, v);
    return v.toStringRef();
  };
  if (str("format") != "gap-policy") throw std::runtime_error(path + ": not a gap-policy checkpoint");
  m.cfg = model_config_from_json(str("config"));
  m.phases = str("phases");
  m.phase_model = str("phase_model");
  if (device != "cpu") {
    if (!torch::cuda::is_available()) throw std::runtime_error("device " + device + ": CUDA is not available");
    m.dev = torch::Device(device);
  }
  m.net = PolicyNet(m.cfg);
  torch::serialize::InputArchive w;
  ar.read("model", w);
  m.net->load(w);
  m.net->to(m.dev);
  m.net->eval();
  return p;
}

ActionChunk Policy::act(const Observation& obs) {
  Impl& m = *impl_;
  const ModelConfig& c = m.cfg;
  const int H = c.history, C = static_cast<int>(c.cameras.size());
  const int h = c.image_height, w = c.image_width;
  if (obs.states.empty()) throw std::invalid_argument("Policy::act: no state");
  if (static_cast<int>(obs.images.size()) != C) throw std::invalid_argument("Policy::act: camera count differs from the model's");
  const size_t src_fs = static_cast<size_t>(obs.width) * static_cast<size_t>(obs.height) * 3;
  for (const auto& cam : obs.images) {
    if (cam.size() != obs.states.size()) throw std::invalid_argument("Policy::act: one frame per state and camera");
    for (const auto& f : cam)
      if (f.size() != src_fs) throw std::invalid_argument("Policy::act: frame size differs from width x height x 3");
  }
  if (!obs.frame_ids.empty()) {
    if (static_cast<int>(obs.frame_ids.size()) != C) throw std::invalid_argument("Policy::act: frame_ids: one list per camera");
    for (const auto& ids : obs.frame_ids)
      if (ids.size() != obs.states.size()) throw std::invalid_argument("Policy::act: frame_ids: one id per state and camera");
  }
  const int n = static_cast<int>(obs.states.size());
  std::vector<float> st(static_cast<size_t>(H * 7));
  for (int t = 0; t < H; ++t) {
    const int j = std::max(0, n - H + t);  // oldest repeated when the history is short
    normalize_state(obs.states[static_cast<size_t>(j)].data(), c, st.data() + t * 7);
  }
  torch::NoGradGuard ng;
  NetInputs in;
  in.state = torch::from_blob(st.data(), {1, H, 7}, torch::kFloat32).to(m.dev);
  torch::Tensor pred;
  ++m.stats.acts;
  if (obs.frame_ids.empty()) {
    const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
    std::vector<uint8_t> img(static_cast<size_t>(H * C) * fs);
    for (int t = 0; t < H; ++t) {
      const int j = std::max(0, n - H + t);
      for (int k = 0; k < C; ++k)
        resize_rgb(obs.images[static_cast<size_t>(k)][static_cast<size_t>(j)].data(), obs.height, obs.width,
                   img.data() + static_cast<size_t>(t * C + k) * fs, h, w);
    }
    in.images = torch::from_blob(img.data(), {1, static_cast<int64_t>(img.size())}, torch::kUInt8).to(m.dev);
    ++m.stats.encoder_calls;
    m.stats.frames_encoded += H * C;
    pred = m.net->forward(in).pred;
  } else {
    pred = m.net->forward_tokens(m.history_tokens(obs), in).pred;
  }
  pred = pred.to(torch::kCPU).contiguous();
  ActionChunk out;
  out.horizon = c.horizon;
  out.actions.resize(static_cast<size_t>(c.horizon * 8));
  to_action(pred.data_ptr<float>(), obs.states.back().data(), obs.orientation.data(), c, out.actions.data());
  return out;
}

// [1][H][C][d] frame tokens of a (validated) observation with frame ids: one encoder call of
// C frames per history step, unless the step's observation is in the cache.
torch::Tensor Policy::Impl::history_tokens(const Observation& obs) {
  const int H = cfg.history, C = static_cast<int>(cfg.cameras.size());
  const int h = cfg.image_height, w = cfg.image_width;
  const int n = static_cast<int>(obs.states.size());
  const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
  std::vector<uint8_t> img(static_cast<size_t>(C) * fs);
  std::vector<CachedObservation> next;  // this history's observations: the cache after this call
  std::vector<torch::Tensor> steps;
  steps.reserve(static_cast<size_t>(H));
  std::vector<uint64_t> ids(static_cast<size_t>(C));
  for (int t = 0; t < H; ++t) {
    const auto j = static_cast<size_t>(std::max(0, n - H + t));
    bool known = true;
    for (int k = 0; k < C; ++k) {
      ids[static_cast<size_t>(k)] = obs.frame_ids[static_cast<size_t>(k)][j];
      known = known && ids[static_cast<size_t>(k)] != 0;
    }
    // Same ids and same bytes: the observation is the one that was encoded (a padded
    // history repeats its oldest; the previous act() saw H - 1 of this one's steps).
    auto same = [&](const CachedObservation& e) {
      if (e.ids != ids) return false;
      for (int k = 0; k < C; ++k)
        if (e.frames[static_cast<size_t>(k)] != obs.images[static_cast<size_t>(k)][j]) {
          ++stats.id_conflicts;
          return false;
        }
      return true;
    };
    torch::Tensor tokens;
    if (cache_on && known) {
      for (const auto& e : next)
        if (same(e)) {
          tokens = e.tokens;
          break;
        }
      if (!tokens.defined())
        for (auto& e : cache)
          if (!e.ids.empty() && same(e)) {
            tokens = e.tokens;
            next.push_back(std::move(e));
            e.ids.clear();  // moved: never matched again
            break;
          }
    }
    if (tokens.defined()) {
      stats.frames_reused += C;
    } else {
      for (int k = 0; k < C; ++k)
        resize_rgb(obs.images[static_cast<size_t>(k)][j].data(), obs.height, obs.width, img.data() + static_cast<size_t>(k) * fs, h, w);
      // The tokens never alias `img` (encode_frames converts it first), so it is refilled next step.
      tokens = net->encode_frames(torch::from_blob(img.data(), {C, h, w, 3}, torch::kUInt8).to(dev));
      ++stats.encoder_calls;
      stats.frames_encoded += C;
      if (cache_on && known) {
        CachedObservation e;
        e.ids = ids;
        for (int k = 0; k < C; ++k) e.frames.push_back(obs.images[static_cast<size_t>(k)][j]);
        e.tokens = tokens;
        next.push_back(std::move(e));
      }
    }
    steps.push_back(tokens);
  }
  if (cache_on) cache = std::move(next);  // unknown ids, older steps: dropped (at most H kept)
  stats.cached_frames = static_cast<int64_t>(cache.size()) * C;
  return torch::stack(steps).unsqueeze(0);
}

void Policy::set_frame_cache(bool on) {
  impl_->cache_on = on;
  if (!on) clear_frame_cache();
}
bool Policy::frame_cache() const noexcept { return impl_->cache_on; }
void Policy::clear_frame_cache() {
  impl_->cache.clear();
  impl_->stats.cached_frames = 0;
}
FrameCacheStats Policy::frame_cache_stats() const noexcept { return impl_->stats; }

namespace {

// The network's parts by their registered names: the checkpoint's keys, hence stable. Used
// to fuse z_v and z_s as forward() does, which features() checks against forward() itself.
template <class T>
std::shared_ptr<T> child(torch::nn::Module& m, const std::string& name) {
  const auto children = m.named_children();
  const auto* c = children.find(name);
  std::shared_ptr<T> out = c != nullptr ? std::dynamic_pointer_cast<T>(*c) : nullptr;
  if (!out) throw std::runtime_error("policy network has no module '" + name + "' of the expected type");
  return out;
}

// The head's prediction from the two chunks' outputs (the fusion as in forward()).
torch::Tensor predict_from(PolicyNetImpl& net, const torch::Tensor& zv, const torch::Tensor& zs) {
  const ModelConfig& c = net.config();
  torch::Tensor z = zv;
  if (uses_proprio(c.method)) {
    if (c.fusion == Fusion::kConcat) {
      z = torch::cat({zv, zs}, 1);
    } else if (c.fusion == Fusion::kSum) {
      z = zv + zs;
    } else {
      const auto gb = child<torch::nn::LinearImpl>(net, "film")->forward(zs).chunk(2, 1);
      z = zv * (1 + gb[0]) + gb[1];
    }
  }
  return child<torch::nn::SequentialImpl>(net, "head")->forward(z).reshape({zv.size(0), c.horizon, 8});
}

void append(std::vector<float>& out, const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kCPU).to(torch::kFloat32).contiguous();
  const float* p = c.data_ptr<float>();
  out.insert(out.end(), p, p + c.numel());
}

}  // namespace

Features Policy::features(const trainer::Dataset& ds, const std::vector<int64_t>& indices, int batch) {
  Impl& m = *impl_;
  const ModelConfig& c = m.cfg;
  if (batch < 1) throw std::invalid_argument("Policy::features: batch must be >= 1");
  check_dataset_matches(ds, c);
  for (int64_t i : indices)
    if (i < 0 || i >= ds.num_samples())
      throw std::out_of_range("Policy::features: sample " + std::to_string(i) + " outside the dataset");
  Features out;
  out.samples = static_cast<int64_t>(indices.size());
  out.vision_dim = c.d_model;
  out.proprio_dim = uses_proprio(c.method) ? c.d_model : 0;
  out.target_dim = c.horizon * 8;
  if (indices.empty()) return out;
  LoaderSpec spec;
  spec.model = c;
  if (!c.cameras.empty()) {
    spec.model.data_height = ds.cameras()[0].height;
    spec.model.data_width = ds.cameras()[0].width;
  }
  spec.shift = 0;
  spec.mask = false;
  spec.global_batch = batch;
  spec.shuffle = false;
  spec.drop_last = false;
  spec.threads = 1;
  BatchLoader loader(ds, indices, spec);
  loader.start_epoch(0);
  torch::NoGradGuard ng;
  m.net->eval();
  const int H = c.history;
  HostBatch hb;
  bool checked = false;
  while (loader.next(hb)) {
    const int64_t B = hb.size;
    NetInputs in;
    in.images = torch::from_blob(hb.images.data(), {B, static_cast<int64_t>(hb.images.size()) / B}, torch::kUInt8).to(m.dev);
    in.state = torch::from_blob(hb.state.data(), {B, H, 7}, torch::kFloat32).to(m.dev);
    NetOutputs o = m.net->forward(in);
    const torch::Tensor& zv = o.vision_features;
    if (!checked) {
      const torch::Tensor again = predict_from(*m.net, zv, o.proprio_features);
      const double diff = (again - o.pred).abs().max().item<double>();
      const double scale = 1.0 + o.pred.abs().max().item<double>();
      if (!(diff <= 1e-4 * scale))
        throw std::runtime_error("Policy::features: the extracted features do not reproduce the network's output "
                                 "(difference " + std::to_string(diff) + "); the network changed, update policy.cpp");
      checked = true;
    }
    append(out.vision, zv);
    if (out.proprio_dim > 0) append(out.proprio, o.proprio_features);
    append(out.prediction, o.pred);
    out.target.insert(out.target.end(), hb.action.begin(), hb.action.end());
  }
  return out;
}

uint64_t Policy::weights_digest() const {
  uint64_t h = 1469598103934665603ULL;
  auto mix = [&h](const torch::Tensor& t) {
    const torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
    const auto* p = static_cast<const uint8_t*>(c.data_ptr());
    const size_t n = static_cast<size_t>(c.numel()) * c.element_size();
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ULL;
  };
  for (const auto& p : impl_->net->named_parameters()) mix(p.value());
  for (const auto& b : impl_->net->named_buffers()) mix(b.value());
  return h;
}

const ModelConfig& Policy::config() const noexcept { return impl_->cfg; }
const std::string& Policy::phases_json() const noexcept { return impl_->phases; }
const std::string& Policy::phase_model() const noexcept { return impl_->phase_model; }

std::optional<trainer::PhaseModel> Policy::load_phase_model() const {
  if (impl_->phase_model.empty()) return std::nullopt;
  return trainer::PhaseModel::from_bytes(impl_->phase_model);
}

}  // namespace gap::trainer_policy
