// Behaviour cloning with GAP, checkpoints and data-parallel training (train.hpp,
// trainer_impl.hpp). The one training TU that includes torch and c10d.
#include "trainer_impl.hpp"
#include "fused_adam.hpp"
#include "gap/common/clock.hpp"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(USE_C10D_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <nlohmann/json.hpp>

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <utility>

namespace gap::trainer_policy {
namespace fs = std::filesystem;
using nlohmann::json;

TorchBatch to_torch(const HostBatch& b, const torch::Device& dev) {
  TorchBatch t;
  t.size = b.size;
  const int64_t B = b.size;
  const int64_t per = B > 0 ? static_cast<int64_t>(b.images.size()) / B : 0;
  const int64_t spb = B > 0 ? static_cast<int64_t>(b.state.size()) / B : 0;
  const int64_t apb = B > 0 ? static_cast<int64_t>(b.action.size()) / B : 0;
  // from_blob + clone: the host batch is recycled by the loader; one copy either way.
  t.images = torch::from_blob(const_cast<uint8_t*>(b.images.data()), {B, per}, torch::kUInt8).clone();
  t.state = torch::from_blob(const_cast<float*>(b.state.data()), {B, spb / 7, 7}, torch::kFloat32).clone();
  t.action = torch::from_blob(const_cast<float*>(b.action.data()), {B, apb / 8, 8}, torch::kFloat32).clone();
  t.rho = torch::from_blob(const_cast<float*>(b.rho.data()), {B}, torch::kFloat32).clone();
  t.keep = torch::from_blob(const_cast<float*>(b.keep.data()), {B}, torch::kFloat32).clone();
  if (static_cast<int64_t>(b.ref_rho.size()) == B)
    t.ref_rho = torch::from_blob(const_cast<float*>(b.ref_rho.data()), {B}, torch::kFloat32).clone();
  t.global_rho_mean = b.global_rho_mean;
  t.global_ref_hi = b.global_ref_hi;
  if (!dev.is_cpu()) {
    t.images = t.images.to(dev, /*non_blocking=*/true);
    t.state = t.state.to(dev, true);
    t.action = t.action.to(dev, true);
    t.rho = t.rho.to(dev, true);
    t.keep = t.keep.to(dev, true);
    if (t.ref_rho.defined()) t.ref_rho = t.ref_rho.to(dev, true);
  }
  return t;
}

torch::Tensor gap_coefficients(const TorchBatch& b, const GapOptions& g) {
  if (g.reduce == GapReduce::kBatch)
    return torch::full({b.size}, gap_coefficient(b.global_rho_mean, g),
                       torch::TensorOptions().dtype(torch::kFloat32).device(b.rho.device()));
  torch::Tensor c = g.formula == GapFormula::kEq5 ? g.lambda * (1.0 - b.rho) : 1.0 - g.lambda * b.rho;
  return c.clamp(0.0, 1.0);
}

// ---------------------------------------------------------------------------------------
// Data-parallel collective.
namespace {

class C10dCollective : public Collective {
 public:
  C10dCollective(int world, int rank, const std::string& master, const torch::Device& dev) : dev_(dev) {
    const auto colon = master.rfind(':');
    if (colon == std::string::npos) throw std::runtime_error("--master must be ADDR:PORT");
    const std::string host = master.substr(0, colon);
    const int port = std::stoi(master.substr(colon + 1));
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(port);
    so.isServer = rank == 0;
    so.numWorkers = static_cast<size_t>(world);
    so.waitWorkers = true;
    so.timeout = std::chrono::seconds(120);
    auto store = c10::make_intrusive<c10d::TCPStore>(host, so);
#if defined(USE_C10D_NCCL)
    if (dev.is_cuda()) {
      auto opts = c10d::ProcessGroupNCCL::Options::create();
      pg_ = c10::make_intrusive<c10d::ProcessGroupNCCL>(store, rank, world, opts);
      return;
    }
#endif
    auto opts = c10d::ProcessGroupGloo::Options::create(std::chrono::seconds(120));
    // Loopback rendezvous: bind gloo to 127.0.0.1 (the hostname may resolve elsewhere);
    // otherwise the interface that routes to this host name (GAP_GLOO_IFACE overrides).
    const char* iface = std::getenv("GAP_GLOO_IFACE");
    if (iface != nullptr && *iface != '\0')
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(iface));
    else if (host == "127.0.0.1" || host == "localhost")
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    opts->threads = 1;
    pg_ = c10::make_intrusive<c10d::ProcessGroupGloo>(store, rank, world, opts);
    gloo_on_cpu_ = !dev.is_cpu();
    world_ = world;
  }

  void allreduce_mean(std::vector<torch::Tensor>& ts) override {
    if (ts.empty()) return;
    // One flat buffer: one collective per step instead of one per parameter.
    std::vector<torch::Tensor> flat_parts;
    flat_parts.reserve(ts.size());
    for (auto& t : ts) flat_parts.push_back(t.reshape({-1}));
    torch::Tensor flat = torch::cat(flat_parts);
    if (gloo_on_cpu_) flat = flat.cpu();
    std::vector<torch::Tensor> v{flat};
    pg_->allreduce(v)->wait();
    flat = v[0].div_(static_cast<double>(pg_->getSize()));
    if (gloo_on_cpu_) flat = flat.to(dev_);
    int64_t off = 0;
    for (auto& t : ts) {
      const int64_t n = t.numel();
      t.copy_(flat.slice(0, off, off + n).view_as(t));
      off += n;
    }
  }

  void broadcast(std::vector<torch::Tensor>& ts) override {
    for (auto& t : ts) {
      torch::Tensor x = gloo_on_cpu_ ? t.detach().cpu() : t.detach();
      std::vector<torch::Tensor> v{x};
      pg_->broadcast(v)->wait();
      if (gloo_on_cpu_) t.detach().copy_(x.to(dev_));
    }
  }

  void barrier() override { pg_->barrier()->wait(); }

 private:
  torch::Device dev_;
  c10::intrusive_ptr<c10d::ProcessGroup> pg_;
  bool gloo_on_cpu_ = false;
  int world_ = 1;
};

}  // namespace

std::unique_ptr<Collective> make_collective(int world_size, int rank, const std::string& master,
                                            const torch::Device& dev) {
  try {
    return std::make_unique<C10dCollective>(world_size, rank, master, dev);
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("data-parallel rendezvous at ") + master + " failed: " + e.what());
  }
}

// ---------------------------------------------------------------------------------------
// PolicyTrainer.

PolicyTrainer::PolicyTrainer(const ModelConfig& cfg, double lr, double weight_decay,
                             const GapOptions& gap, const torch::Device& dev)
    : cfg_(cfg), lr_(lr), gap_(gap), dev_(dev) {
  net_ = PolicyNet(cfg_);
  net_->to(dev_);
  std::vector<torch::Tensor> main = net_->vision_parameters();
  for (auto& p : net_->head_parameters()) main.push_back(p);
  std::vector<torch::optim::OptimizerParamGroup> groups;
  auto opts = [&] { return std::make_unique<torch::optim::AdamOptions>(torch::optim::AdamOptions(lr).weight_decay(weight_decay)); };
  groups.emplace_back(main, opts());
  if (!net_->proprio_parameters().empty()) {
    groups.emplace_back(net_->proprio_parameters(), opts());
    proprio_group_ = 1;
  }
  opt_ = std::make_unique<torch::optim::Adam>(groups, torch::optim::AdamOptions(lr).weight_decay(weight_decay));
}

StepLoss PolicyTrainer::forward_backward(const TorchBatch& b, bool gap_on) {
  net_->train();
  opt_->zero_grad();
  NetInputs in;
  in.images = b.images;
  in.state = b.state;
  if (cfg_.method == Method::kMask) in.keep = b.keep;
  if (gap_on && cfg_.method == Method::kGap && gap_.apply != GapApply::kLr)
    in.grad_coef = gap_coefficients(b, gap_);
  NetOutputs out = net_->forward(in);
  torch::Tensor bc = torch::mse_loss(out.pred, b.action);
  torch::Tensor loss = bc;
  StepLoss r;
  if (out.aux_loss.defined()) {
    loss = loss + cfg_.aux_weight * out.aux_loss;
    r.aux = out.aux_loss.item<double>();
  }
  loss.backward();
  r.total = loss.item<double>();
  r.bc = bc.item<double>();
  return r;
}

double PolicyTrainer::proprio_lr(const TorchBatch& b, bool gap_on) const {
  // Learning-rate scaling by the (global) batch mean: the factor Adam does not cancel.
  if (gap_on && cfg_.method == Method::kGap && gap_.apply != GapApply::kGrad)
    return lr_ * gap_coefficient(b.global_rho_mean, gap_);
  return lr_;
}

namespace {
// Copies `ps` into `into` (allocated on first use) / the norm of ps - into.
void keep_copy(const std::vector<torch::Tensor>& ps, std::vector<torch::Tensor>& into) {
  torch::NoGradGuard ng;
  if (into.size() != ps.size()) {
    into.clear();
    for (const auto& p : ps) into.push_back(p.detach().clone());
    return;
  }
  for (size_t i = 0; i < ps.size(); ++i) into[i].copy_(ps[i].detach());
}
double moved(const std::vector<torch::Tensor>& ps, const std::vector<torch::Tensor>& before) {
  if (ps.empty()) return -1.0;
  torch::NoGradGuard ng;
  double s = 0.0;
  for (size_t i = 0; i < ps.size(); ++i) s += (ps[i].detach() - before[i]).pow(2).sum().item<double>();
  return std::sqrt(s);
}
}  // namespace

StepLoss PolicyTrainer::step(const TorchBatch& b, bool gap_on, Collective* coll) {
  StepLoss r = forward_backward(b, gap_on);
  if (coll != nullptr) {
    std::vector<torch::Tensor> grads;
    for (auto& p : net_->parameters())
      if (p.grad().defined()) grads.push_back(p.mutable_grad());
    coll->allreduce_mean(grads);
  }
  if (proprio_group_ >= 0) {
    const double lr = proprio_lr(b, gap_on);
    static_cast<torch::optim::AdamOptions&>(opt_->param_groups()[static_cast<size_t>(proprio_group_)].options()).lr(lr);
    r.lr_proprio = lr;
  }
  if (measure_steps_) {
    keep_copy(net_->vision_parameters(), before_vision_);
    keep_copy(net_->proprio_parameters(), before_proprio_);
  }
  adam_step(*opt_);
  if (measure_steps_) {
    r.step_vision = moved(net_->vision_parameters(), before_vision_);
    r.step_proprio = moved(net_->proprio_parameters(), before_proprio_);
  }
  return r;
}

double PolicyTrainer::eval_loss(const TorchBatch& b) {
  torch::NoGradGuard ng;
  net_->eval();
  NetInputs in;
  in.images = b.images;
  in.state = b.state;
  const double v = torch::mse_loss(net_->forward(in).pred, b.action).item<double>();
  net_->train();
  return v;
}

PhaseNorms PolicyTrainer::phase_norms(const TorchBatch& b, bool gap_on) {
  net_->eval();
  NetInputs in;
  in.images = b.images;
  in.state = b.state;
  // Per-sample BC loss, then the mean over each phase group: gradient norms are then
  // comparable between groups of different sizes.
  auto per_sample = [&](const NetInputs& x) { return (net_->forward(x).pred - b.action).pow(2).mean({1, 2}); };
  torch::Tensor per = per_sample(in);
  torch::Tensor hi = ((b.ref_rho.defined() ? b.ref_rho : b.rho) > 0.5).to(torch::kFloat32);
  torch::Tensor lo = 1.0 - hi;
  PhaseNorms r;
  r.n_hi = static_cast<int64_t>(hi.sum().item<double>());
  r.n_lo = b.size - r.n_hi;
  const auto vp = net_->vision_parameters();
  const auto pp = net_->proprio_parameters();
  std::vector<torch::Tensor> all = vp;
  all.insert(all.end(), pp.begin(), pp.end());
  // The part of the Adam step from the current optimiser state that gradient `g` of parameter
  // `p` is responsible for: step(g) - step(0), both with Adam's own arithmetic (adam_step:
  // weight decay, momentum, second moment updated by the gradient, bias corrections) at the
  // learning rate `lr`; step(0) is what momentum alone would do. Undefined before p's first step.
  const auto& o0 = static_cast<const torch::optim::AdamOptions&>(opt_->param_groups()[0].options());
  const double b1 = std::get<0>(o0.betas()), b2 = std::get<1>(o0.betas()), eps = o0.eps(), wd = o0.weight_decay();
  auto marginal = [&](const torch::Tensor& p, const torch::Tensor& g, double lr) -> torch::Tensor {
    auto it = opt_->state().find(c10::guts::to_string(p.unsafeGetTensorImpl()));
    if (it == opt_->state().end() || !it->second) return {};
    const auto& st = static_cast<const torch::optim::AdamParamState&>(*it->second);
    const double t = static_cast<double>(st.step() + 1);
    const double bc1 = 1.0 - std::pow(b1, t), bc2 = 1.0 - std::pow(b2, t);
    auto step = [&](const torch::Tensor& grad) {
      const torch::Tensor ge = wd != 0.0 ? grad + wd * p.detach() : grad;
      const torch::Tensor m = b1 * st.exp_avg() + (1.0 - b1) * ge;
      const torch::Tensor v = b2 * st.exp_avg_sq() + (1.0 - b2) * ge * ge;
      return (lr / bc1) * m / (v.sqrt() / std::sqrt(bc2) + eps);
    };
    return step(g) - step(torch::zeros_like(g));
  };
  // sqrt(sum of squares) over params [begin, end) of `g`; with `lr` > 0 of the part of the Adam
  // step each gradient makes at that learning rate (-1 where Adam has no state yet).
  auto norm_of = [&](const std::vector<torch::Tensor>& g, const std::vector<torch::Tensor>& ps, size_t begin,
                     double lr) {
    double sum = 0;
    for (size_t i = 0; i < ps.size(); ++i) {
      const torch::Tensor& gi = g[begin + i];
      if (!gi.defined()) continue;
      if (lr <= 0) {
        sum += gi.pow(2).sum().item<double>();
        continue;
      }
      const torch::Tensor u = marginal(ps[i], gi, lr);
      if (!u.defined()) return -1.0;
      sum += u.pow(2).sum().item<double>();
    }
    return std::sqrt(sum);
  };
  const double lr_v = o0.lr();
  const double lr_p = proprio_lr(b, gap_on);
  const bool hook = gap_on && cfg_.method == Method::kGap && gap_.apply != GapApply::kLr && !pp.empty();
  torch::Tensor per_adj;
  if (hook) {
    NetInputs adj = in;
    adj.grad_coef = gap_coefficients(b, gap_);
    per_adj = per_sample(adj);
  }
  auto norms = [&](const torch::Tensor& mask, int64_t n, double& v, double& p, double& av, double& ap, bool retain) {
    if (n == 0) return;
    torch::Tensor l = (per * mask).sum() / static_cast<double>(n);
    auto g = torch::autograd::grad({l}, all, {}, retain, false, /*allow_unused=*/true);
    v = norm_of(g, vp, 0, 0.0);
    av = norm_of(g, vp, 0, lr_v);
    if (pp.empty()) return;
    p = norm_of(g, pp, vp.size(), 0.0);
    if (hook) {  // the proprioception chunk's gradient as GAP's hook adjusts it
      torch::Tensor la = (per_adj * mask).sum() / static_cast<double>(n);
      g = torch::autograd::grad({la}, pp, {}, retain, false, /*allow_unused=*/true);
      ap = norm_of(g, pp, 0, lr_p);
    } else {
      ap = norm_of(g, pp, vp.size(), lr_p);
    }
  };
  norms(hi, r.n_hi, r.vision_hi, r.proprio_hi, r.adam_vision_hi, r.adam_proprio_hi, true);
  norms(lo, r.n_lo, r.vision_lo, r.proprio_lo, r.adam_vision_lo, r.adam_proprio_lo, false);
  net_->train();
  return r;
}

namespace {
// The default CPU generator's state as a tensor (dropout draws from it).
torch::Tensor rng_state() {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lk(gen.mutex());
  return gen.get_state();
}
void set_rng_state(const torch::Tensor& s) {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lk(gen.mutex());
  gen.set_state(s);
}
std::string read_string(torch::serialize::InputArchive& ar, const std::string& key) {
  c10::IValue v;
  ar.read(key, v);
  return v.toStringRef();
}
}  // namespace

void PolicyTrainer::save(const std::string& path, const std::string& train_json,
                         const std::string& state_json, const std::string& phases_json,
                         const std::string& phase_model) const {
  torch::serialize::OutputArchive ar;
  ar.write("format", c10::IValue(std::string("gap-policy")));
  ar.write("version", c10::IValue(static_cast<int64_t>(1)));
  ar.write("config", c10::IValue(to_json(cfg_)));
  ar.write("train", c10::IValue(train_json));
  ar.write("state", c10::IValue(state_json));
  ar.write("phases", c10::IValue(phases_json));
  ar.write("phase_model", c10::IValue(phase_model));
  torch::serialize::OutputArchive m;
  net_->save(m);
  ar.write("model", m);
  torch::serialize::OutputArchive o;
  opt_->save(o);
  ar.write("optim", o);
  ar.write("rng", rng_state());
  const std::string tmp = path + ".tmp";
  ar.save_to(tmp);
  fs::rename(tmp, path);
}

std::string PolicyTrainer::load_training_state(const std::string& path) {
  torch::serialize::InputArchive ar;
  ar.load_from(path);
  if (read_string(ar, "format") != "gap-policy") throw std::runtime_error(path + ": not a gap-policy checkpoint");
  torch::serialize::InputArchive m;
  ar.read("model", m);
  net_->load(m);
  net_->to(dev_);
  torch::serialize::InputArchive o;
  ar.read("optim", o);
  opt_->load(o);
  torch::Tensor rng;
  ar.read("rng", rng);
  set_rng_state(rng);
  return read_string(ar, "state");
}

std::string read_checkpoint_config(const std::string& path) {
  torch::serialize::InputArchive ar;
  ar.load_from(path);
  if (read_string(ar, "format") != "gap-policy") throw std::runtime_error(path + ": not a gap-policy checkpoint");
  return read_string(ar, "config");
}

// ---------------------------------------------------------------------------------------
// The training run.

std::string to_json(const EpochRecord& r) {
  json j{{"epoch", r.epoch},
         {"step", r.step},
         {"train_loss", r.train_loss},
         {"aux_loss", r.aux_loss},
         {"val_loss", r.val_loss},
         {"gap_fraction", r.gap_fraction},
         {"lr_proprio", r.lr_proprio},
         {"grad_vision_hi", r.grad_vision_hi},
         {"grad_vision_lo", r.grad_vision_lo},
         {"grad_proprio_hi", r.grad_proprio_hi},
         {"grad_proprio_lo", r.grad_proprio_lo},
         {"n_hi", r.n_hi},
         {"n_lo", r.n_lo},
         {"adam_vision_hi", r.adam_vision_hi},
         {"adam_vision_lo", r.adam_vision_lo},
         {"adam_proprio_hi", r.adam_proprio_hi},
         {"adam_proprio_lo", r.adam_proprio_lo},
         {"step_vision", r.step_vision},
         {"step_proprio", r.step_proprio},
         {"step_vision_hi", r.step_vision_hi},
         {"step_vision_lo", r.step_vision_lo},
         {"step_proprio_hi", r.step_proprio_hi},
         {"step_proprio_lo", r.step_proprio_lo},
         {"seconds", r.seconds},
         {"cpu_seconds", r.cpu_seconds},
         {"samples_per_s", r.samples_per_s}};
  return j.dump();
}

namespace {

EpochRecord record_from_json(const json& j) {
  EpochRecord r;
  r.epoch = j.at("epoch").get<int>();
  r.step = j.at("step").get<int64_t>();
  r.train_loss = j.at("train_loss").get<double>();
  r.aux_loss = j.at("aux_loss").get<double>();
  r.val_loss = j.at("val_loss").get<double>();
  r.gap_fraction = j.at("gap_fraction").get<double>();
  r.lr_proprio = j.at("lr_proprio").get<double>();
  r.grad_vision_hi = j.at("grad_vision_hi").get<double>();
  r.grad_vision_lo = j.at("grad_vision_lo").get<double>();
  r.grad_proprio_hi = j.at("grad_proprio_hi").get<double>();
  r.grad_proprio_lo = j.at("grad_proprio_lo").get<double>();
  r.n_hi = j.at("n_hi").get<int64_t>();
  r.n_lo = j.at("n_lo").get<int64_t>();
  // The update measurements: absent in checkpoints before 2026-12-18 (-1: not measured).
  for (auto [key, field] : {std::pair{"adam_vision_hi", &r.adam_vision_hi}, {"adam_vision_lo", &r.adam_vision_lo},
                            {"adam_proprio_hi", &r.adam_proprio_hi}, {"adam_proprio_lo", &r.adam_proprio_lo},
                            {"step_vision", &r.step_vision}, {"step_proprio", &r.step_proprio},
                            {"step_vision_hi", &r.step_vision_hi}, {"step_vision_lo", &r.step_vision_lo},
                            {"step_proprio_hi", &r.step_proprio_hi}, {"step_proprio_lo", &r.step_proprio_lo}})
    *field = j.value(key, -1.0);
  r.seconds = j.at("seconds").get<double>();
  r.cpu_seconds = j.value("cpu_seconds", 0.0);  // absent in checkpoints before 2026-12-18
  r.samples_per_s = j.at("samples_per_s").get<double>();
  return r;
}

std::string fmt_duration(double s) {
  char buf[32];
  const int t = static_cast<int>(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%dh%02dm", t / 3600, (t / 60) % 60);
  else
    std::snprintf(buf, sizeof buf, "%dm%02ds", t / 60, t % 60);
  return buf;
}

// A one-line progress bar on stderr: epoch, step, loss, samples/s and ETA.
void progress_line(int epoch, int epochs, int64_t step_in_epoch, int64_t steps_per_epoch,
                   double loss, double sps, double eta_s) {
  const int width = 24;
  const int fill = steps_per_epoch > 0 ? static_cast<int>(width * step_in_epoch / steps_per_epoch) : 0;
  std::string bar(static_cast<size_t>(fill), '#');
  bar.resize(static_cast<size_t>(width), '.');
  std::fprintf(stderr, "\r[%s] epoch %d/%d step %lld/%lld loss %.4f %.1f samples/s ETA %s   ",
               bar.c_str(), epoch + 1, epochs, static_cast<long long>(step_in_epoch),
               static_cast<long long>(steps_per_epoch), loss, sps, fmt_duration(eta_s).c_str());
  std::fflush(stderr);
}

torch::Device parse_device(const std::string& s) {
  if (s == "cpu") return torch::Device(torch::kCPU);
  if (s.rfind("cuda", 0) == 0) {
    if (!torch::cuda::is_available())
      throw std::runtime_error("--device " + s + ": CUDA is not available (libtorch without CUDA or no GPU)");
    return torch::Device(s);
  }
  throw std::runtime_error("--device must be cpu or cuda[:N]");
}

std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot read " + path);
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

TrainSummary train_policy(const TrainOptions& o) {
  const auto t_start = std::chrono::steady_clock::now();
  if (o.epochs < 1 || o.batch < 1) throw std::runtime_error("--epochs and --batch must be positive");
  const torch::Device dev = parse_device(o.device);
  int threads = o.threads;
  if (threads <= 0) {
    // Ranks on one host share its cores (loopback rendezvous means one host).
    const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    const bool local = o.master.rfind("127.", 0) == 0 || o.master.rfind("localhost", 0) == 0;
    threads = std::max(1, local ? hw / std::max(1, o.world_size) : hw);
  }
  set_compute_threads(threads);
  torch::manual_seed(o.seed);

  trainer::Dataset ds = trainer::Dataset::open(o.data);
  const std::vector<int64_t> train_idx = split_indices(ds, "train");
  const std::vector<int64_t> val_idx = split_indices(ds, "val");
  const bool resuming = o.resume && fs::exists(o.out);
  ModelConfig cfg = o.model;
  if (resuming) {
    cfg = model_config_from_json(read_checkpoint_config(o.out));
  } else {
    fit_data_config(ds, train_idx, cfg);
  }
  std::string phases_json = "{}";
  bool has_phases = false;
  {
    const json man = json::parse(ds.manifest_text());
    if (man.contains("phases")) phases_json = man["phases"].dump();
    has_phases = man.contains("phases") && man["phases"].is_object() && !man["phases"].empty();
  }
  // Without `gap-train phases` rho is all zeros and GAP would silently train as concat.
  if (cfg.method == Method::kGap && o.gap.rho == GapRho::kLstm && !has_phases)
    throw std::invalid_argument("policy: --method gap needs phase labels (rho) in the dataset: run `gap-train phases "
                                "--data " + o.data + "` first (or choose --gap-rho expert | constant)");
  const bool has_expert = has_expert_switches(ds);
  if (cfg.method == Method::kGap && o.gap.rho == GapRho::kExpert && !has_expert)
    throw std::invalid_argument("policy: --gap-rho expert needs expert phase labels (EXPERT_PHASE in the logs, "
                                "expert_phase.i32) with at least one change of phase; " + o.data + " has none");
  // GAP's rho (the dataset's unless --gap-rho says otherwise) and the diagnostics' reference
  // rho, the same for every variant whatever its --gap-rho (--diag-rho; auto: the dataset's
  // rho.f32, else the expert indicator).
  std::shared_ptr<const std::vector<float>> gap_rho, ref_rho;
  if (o.gap.rho != GapRho::kLstm) gap_rho = std::make_shared<const std::vector<float>>(gap_rho_values(ds, o.gap));
  if (o.diag_rho != "auto" && o.diag_rho != "dataset" && o.diag_rho != "expert")
    throw std::invalid_argument("policy: --diag-rho must be auto, dataset or expert");
  if ((o.diag_rho == "dataset" && !has_phases) || (o.diag_rho == "expert" && !has_expert))
    throw std::invalid_argument("policy: --diag-rho " + o.diag_rho + ": " + o.data + " has no " +
                                (o.diag_rho == "dataset" ? "phase labels (gap-train phases)" : "change of expert phase"));
  const std::string split_rho = o.diag_rho != "auto" ? o.diag_rho : has_phases ? "dataset" : has_expert ? "expert" : "none";
  if (split_rho == "expert")
    ref_rho = std::make_shared<const std::vector<float>>(expert_transition_rho(ds, o.gap.expert_window));
  // The phase model travels with the policy: --phase-model, else the one `gap-train
  // phases` leaves in the dataset (DS/phase_model.bin), else none.
  std::string phase_model;
  if (!o.phase_model.empty())
    phase_model = read_file(o.phase_model);
  else if (fs::exists(fs::path(o.data) / "phase_model.bin"))
    phase_model = read_file((fs::path(o.data) / "phase_model.bin").string());

  PolicyTrainer tr(cfg, o.lr, o.weight_decay, o.gap, dev);
  std::vector<EpochRecord> records;
  int start_epoch = 0;
  int64_t step = 0;
  if (resuming) {
    const json st = json::parse(tr.load_training_state(o.out));
    start_epoch = st.at("epochs_done").get<int>();
    step = st.at("step").get<int64_t>();
    for (const auto& r : st.at("records")) records.push_back(record_from_json(r));
  }
  std::unique_ptr<Collective> coll;
  if (o.world_size > 1) {
    coll = make_collective(o.world_size, o.rank, o.master, dev);
    std::vector<torch::Tensor> ps = tr.net()->parameters();
    torch::NoGradGuard ng;
    coll->broadcast(ps);
  }
  const bool lead = o.rank == 0;

  LoaderSpec ls;
  ls.model = cfg;
  ls.shift = effective_augment_shift(o.augment_shift, cfg);
  ls.mask = cfg.method == Method::kMask;
  ls.global_batch = o.batch;
  ls.world_size = o.world_size;
  ls.rank = o.rank;
  ls.seed = o.seed;
  ls.threads = o.loader_threads;
  ls.max_batches = o.max_steps_per_epoch;
  ls.rho = gap_rho;
  ls.ref_rho = ref_rho;
  BatchLoader loader(ds, train_idx, ls);
  const int64_t spe = loader.batches_per_epoch();
  if (spe < 1)
    throw std::runtime_error("policy: " + std::to_string(train_idx.size()) + " training samples < batch " +
                             std::to_string(o.batch));
  const int64_t total_steps = spe * o.epochs;
  std::unique_ptr<BatchLoader> val_loader, diag_loader;
  if (lead && !val_idx.empty()) {
    LoaderSpec vs = ls;
    vs.shift = 0;
    vs.mask = false;
    vs.world_size = 1;
    vs.rank = 0;
    vs.shuffle = false;
    vs.drop_last = false;
    vs.threads = 1;
    vs.max_batches = o.max_val_batches;
    val_loader = std::make_unique<BatchLoader>(ds, val_idx, vs);
  }
  if (lead && o.diag_batches > 0) {
    LoaderSpec dsp = ls;
    dsp.shift = 0;
    dsp.mask = false;
    dsp.world_size = 1;
    dsp.rank = 0;
    dsp.drop_last = false;
    dsp.threads = 0;
    dsp.seed = o.seed ^ 0xd1a6ULL;  // a fixed sample of the training set, mixed phases
    dsp.max_batches = o.diag_batches;
    diag_loader = std::make_unique<BatchLoader>(ds, train_idx, dsp);
  }
  const std::string train_json = to_json(o);
  // The training set's share of transition samples (reference rho > 0.5): batches above it
  // count as "hi" for the step-norm split.
  double ref_share = 0.0;
  {
    const float* rr = ref_rho ? ref_rho->data() : ds.rho();
    for (const int64_t i : train_idx) ref_share += rr[i] > 0.5f ? 1.0 : 0.0;
    ref_share /= static_cast<double>(std::max<size_t>(train_idx.size(), 1));
  }
  tr.set_measure_steps(lead && o.diag_batches > 0);

  TrainSummary sum;
  int64_t samples_this_run = 0;
  double train_seconds = 0.0;
  const int last_epoch = o.stop_after_epochs > 0 ? std::min(o.epochs, o.stop_after_epochs) : o.epochs;
  for (int epoch = start_epoch; epoch < last_epoch; ++epoch) {
    loader.start_epoch(epoch);
    EpochRecord rec;
    rec.epoch = epoch;
    const auto t0 = std::chrono::steady_clock::now();
    const double cpu0 = gap::process_cpu_seconds();
    HostBatch hb;
    int64_t k = 0, gap_steps = 0;
    double loss_sum = 0, aux_sum = 0, lr_sum = 0;
    bool last_gap_on = false;
    // Step norms: [vision, proprio] x [all, hi batches, lo batches], sums and counts.
    double step_sum[2][3] = {{0, 0, 0}, {0, 0, 0}};
    int64_t step_n[2][3] = {{0, 0, 0}, {0, 0, 0}};
    while (loader.next(hb)) {
      const TorchBatch tb = to_torch(hb, dev);
      const bool gap_on = cfg.method == Method::kGap && gap_active(step, total_steps, o.gap);
      const StepLoss sl = tr.step(tb, gap_on, coll.get());
      last_gap_on = gap_on;
      const double norms[2] = {sl.step_vision, sl.step_proprio};
      for (int c = 0; c < 2; ++c)
        if (norms[c] >= 0)
          for (const int g : {0, tb.global_ref_hi > ref_share ? 1 : 2}) {
            step_sum[c][g] += norms[c];
            ++step_n[c][g];
          }
      ++step;
      ++k;
      gap_steps += gap_on ? 1 : 0;
      loss_sum += sl.bc;
      aux_sum += sl.aux;
      lr_sum += sl.lr_proprio;
      if (lead && o.progress) {
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        const double sps = static_cast<double>(k * o.batch) / std::max(el, 1e-9);
        const double done_here = static_cast<double>((epoch - start_epoch) * spe + k);
        const double left = static_cast<double>((last_epoch - start_epoch) * spe) - done_here;
        const double per_step = (train_seconds + el) / std::max(done_here, 1.0);
        progress_line(epoch, o.epochs, k, spe, loss_sum / static_cast<double>(k), sps, left * per_step);
      }
    }
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rec.cpu_seconds = gap::process_cpu_seconds() - cpu0;
    train_seconds += rec.seconds;
    samples_this_run += k * o.batch;
    rec.step = step;
    rec.train_loss = loss_sum / static_cast<double>(std::max<int64_t>(k, 1));
    rec.aux_loss = aux_sum / static_cast<double>(std::max<int64_t>(k, 1));
    rec.lr_proprio = lr_sum / static_cast<double>(std::max<int64_t>(k, 1));
    rec.gap_fraction = static_cast<double>(gap_steps) / static_cast<double>(std::max<int64_t>(k, 1));
    rec.samples_per_s = static_cast<double>(k * o.batch) / std::max(rec.seconds, 1e-9);
    {
      double* out[2][3] = {{&rec.step_vision, &rec.step_vision_hi, &rec.step_vision_lo},
                           {&rec.step_proprio, &rec.step_proprio_hi, &rec.step_proprio_lo}};
      for (int c = 0; c < 2; ++c)
        for (int g = 0; g < 3; ++g)
          if (step_n[c][g] > 0) *out[c][g] = step_sum[c][g] / static_cast<double>(step_n[c][g]);
    }
    if (lead) {
      if (val_loader) {
        val_loader->start_epoch(0);
        double vs = 0;
        int64_t vn = 0;
        while (val_loader->next(hb)) {
          vs += tr.eval_loss(to_torch(hb, dev)) * hb.size;
          vn += hb.size;
        }
        rec.val_loss = vn > 0 ? vs / static_cast<double>(vn) : -1.0;
      }
      if (diag_loader) {
        diag_loader->start_epoch(0);
        double s[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        int n[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        while (diag_loader->next(hb)) {
          const PhaseNorms pn = tr.phase_norms(to_torch(hb, dev), last_gap_on);
          const double v[8] = {pn.vision_hi,      pn.vision_lo,      pn.proprio_hi,      pn.proprio_lo,
                               pn.adam_vision_hi, pn.adam_vision_lo, pn.adam_proprio_hi, pn.adam_proprio_lo};
          for (int q = 0; q < 8; ++q)
            if (v[q] >= 0) {
              s[q] += v[q];
              ++n[q];
            }
          rec.n_hi += pn.n_hi;
          rec.n_lo += pn.n_lo;
        }
        double* out[8] = {&rec.grad_vision_hi, &rec.grad_vision_lo, &rec.grad_proprio_hi, &rec.grad_proprio_lo,
                          &rec.adam_vision_hi, &rec.adam_vision_lo, &rec.adam_proprio_hi, &rec.adam_proprio_lo};
        for (int q = 0; q < 8; ++q) *out[q] = n[q] ? s[q] / n[q] : -1;
      }
      records.push_back(rec);
      if (o.progress) {
        std::fprintf(stderr, "\repoch %d/%d: train %.5f val %.5f  |g| vision hi/lo %.3g/%.3g proprio hi/lo %.3g/%.3g  %.1f samples/s%20s\n",
                     epoch + 1, o.epochs, rec.train_loss, rec.val_loss, rec.grad_vision_hi, rec.grad_vision_lo,
                     rec.grad_proprio_hi, rec.grad_proprio_lo, rec.samples_per_s, "");
      }
      json st;
      st["epochs_done"] = epoch + 1;
      st["step"] = step;
      st["total_steps"] = total_steps;
      st["records"] = json::array();
      for (const auto& r : records) st["records"].push_back(json::parse(to_json(r)));
      tr.save(o.out, train_json, st.dump(), phases_json, phase_model);
      {
        // The JSONL is rewritten from the records so that a resumed run has one clean file.
        std::ofstream f(o.out + ".jsonl", std::ios::trunc);
        f << R"({"type":"header","diag_split":")" << split_rho << R"(","options":)" << train_json << "}\n";
        for (const auto& r : records) f << to_json(r) << "\n";
        if (!f) throw std::runtime_error("cannot write " + o.out + ".jsonl");
      }
      write_curves_png(records, o.out + ".png");
    } else {
      records.push_back(rec);
    }
    if (coll) coll->barrier();
    sum.epochs_done = epoch + 1;
  }
  if (sum.epochs_done == 0) sum.epochs_done = start_epoch;
  sum.steps = step;
  sum.records = records;
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  sum.samples_per_s = static_cast<double>(samples_this_run) / std::max(train_seconds, 1e-9);
  return sum;
}

}  // namespace gap::trainer_policy
