// Inference from a checkpoint (policy.hpp).
#include "gap/trainer_policy/policy.hpp"

#include <stdexcept>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "model.hpp"

namespace gap::trainer_policy {

struct Policy::Impl {
  ModelConfig cfg;
  std::string phases, phase_model;
  torch::Device dev{torch::kCPU};
  PolicyNet net{nullptr};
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
  const ModelConfig& c = impl_->cfg;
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
  const int n = static_cast<int>(obs.states.size());
  const size_t fs = static_cast<size_t>(h) * static_cast<size_t>(w) * 3;
  std::vector<uint8_t> img(static_cast<size_t>(H * C) * fs);
  std::vector<float> st(static_cast<size_t>(H * 7));
  for (int t = 0; t < H; ++t) {
    const int j = std::max(0, n - H + t);  // oldest repeated when the history is short
    normalize_state(obs.states[static_cast<size_t>(j)].data(), c, st.data() + t * 7);
    for (int k = 0; k < C; ++k)
      resize_rgb(obs.images[static_cast<size_t>(k)][static_cast<size_t>(j)].data(), obs.height, obs.width,
                 img.data() + static_cast<size_t>(t * C + k) * fs, h, w);
  }
  torch::NoGradGuard ng;
  NetInputs in;
  in.images = torch::from_blob(img.data(), {1, static_cast<int64_t>(img.size())}, torch::kUInt8).to(impl_->dev);
  in.state = torch::from_blob(st.data(), {1, H, 7}, torch::kFloat32).to(impl_->dev);
  torch::Tensor pred = impl_->net->forward(in).pred.to(torch::kCPU).contiguous();
  ActionChunk out;
  out.horizon = c.horizon;
  out.actions.resize(static_cast<size_t>(c.horizon * 8));
  to_action(pred.data_ptr<float>(), obs.states.back().data(), obs.orientation.data(), c, out.actions.data());
  return out;
}

namespace {

// The network's parts by their registered names: the checkpoint's keys, hence stable. Used
// to take the vision chunk's output, which forward() does not return, without touching the
// network's code; features() checks the result against forward() itself.
template <class T>
std::shared_ptr<T> child(torch::nn::Module& m, const std::string& name) {
  const auto children = m.named_children();
  const auto* c = children.find(name);
  std::shared_ptr<T> out = c != nullptr ? std::dynamic_pointer_cast<T>(*c) : nullptr;
  if (!out) throw std::runtime_error("policy network has no module '" + name + "' of the expected type");
  return out;
}

torch::Tensor parameter(torch::nn::Module& m, const std::string& name) {
  const auto params = m.named_parameters(/*recurse=*/false);
  const auto* p = params.find(name);
  if (p == nullptr) throw std::runtime_error("policy network has no parameter '" + name + "'");
  return *p;
}

// z_v [B][d]: the same computation as PolicyNetImpl::forward's vision chunk.
torch::Tensor vision_features(PolicyNetImpl& net, const torch::Tensor& images) {
  const ModelConfig& c = net.config();
  const int64_t B = images.size(0), H = c.history, C = static_cast<int64_t>(c.cameras.size()), d = c.d_model;
  torch::Tensor x = images.reshape({B * H * C, c.image_height, c.image_width, 3})
                        .permute({0, 3, 1, 2})
                        .to(torch::kFloat32)
                        .div_(255.0)
                        .sub_(0.5)
                        .div_(0.25);
  auto encoder = child<ImageEncoderImpl>(net, "encoder");
  auto vproj = child<torch::nn::LinearImpl>(net, "vproj");
  auto vtrans = child<TemporalTransformerImpl>(net, "vtrans");
  torch::Tensor f = vproj->forward(encoder->forward(x)).reshape({B, H, C, d});
  torch::Tensor tok = f + parameter(net, "cam_embed").reshape({1, 1, C, d}) +
                      parameter(net, "vtime_embed").reshape({1, H, 1, d});
  tok = vtrans->forward(tok.reshape({B, H * C, d}).transpose(0, 1));
  return tok.slice(0, (H - 1) * C, H * C).mean(0);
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
    torch::Tensor zv = vision_features(*m.net, in.images);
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
