// Tests of the vision-proprioception policy: GAP's hook and application modes, the
// schedule, every method and fusion, overfitting, checkpoints, bit-for-bit resume and
// data-parallel training on loopback. Tiny networks, fixed seeds, one thread.
// Torch first: glog (through torch) defines CHECK, which must give way to Catch's.
#include "model.hpp"
#include "trainer_impl.hpp"
#undef CHECK
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "gap/trainer_policy/loader.hpp"
#include "gap/trainer_policy/policy.hpp"
#include "gap/trainer_policy/train.hpp"
#include "synthetic.hpp"

using namespace gap::trainer_policy;
using gap::trainer_policy::testing::make_synthetic_dataset;
using gap::trainer_policy::testing::SyntheticSpec;
using gap::trainer_policy::testing::tiny_config;
namespace fs = std::filesystem;

namespace {

const torch::Device kCpu(torch::kCPU);

std::string scratch(const std::string& name) {
  const fs::path p = fs::path(GAP_BINARY_DIR) / "tests" / "trainer_policy_scratch" / name;
  fs::create_directories(p);
  return p.string();
}

// The shared small dataset, built once per process in a directory of its own (ctest -j
// runs test cases as parallel processes) and removed at exit.
struct ScratchDataset {
  std::string dir = make_synthetic_dataset(scratch("ds-" + std::to_string(getpid())) + "/data", SyntheticSpec{});
  ~ScratchDataset() {
    std::error_code ec;
    fs::remove_all(fs::path(dir).parent_path(), ec);
  }
};
const std::string& dataset_dir() {
  static const ScratchDataset ds;
  return ds.dir;
}

// A fixed training batch of `n` samples for a config fitted to the dataset.
struct Fixture {
  gap::trainer::Dataset ds = gap::trainer::Dataset::open(dataset_dir());
  ModelConfig cfg;
  explicit Fixture(ModelConfig c) : cfg(std::move(c)) { fit_data_config(ds, split_indices(ds, "train"), cfg); }
  TorchBatch batch(int n, int epoch = 0, int shift = 0) {
    LoaderSpec s;
    s.model = cfg;
    s.global_batch = n;
    s.threads = 0;
    s.shift = shift;
    s.seed = 11;
    BatchLoader l(ds, split_indices(ds, "train"), s);
    l.start_epoch(epoch);
    HostBatch hb;
    REQUIRE(l.next(hb));
    return to_torch(hb, kCpu);
  }
};

struct Grads {
  std::vector<torch::Tensor> vision, proprio, head;
};

std::vector<torch::Tensor> grads_of(const std::vector<torch::Tensor>& ps) {
  std::vector<torch::Tensor> g;
  for (const auto& p : ps) g.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  return g;
}

// Gradients of the BC loss with an optional GAP coefficient on the proprioceptive features.
Grads bc_grads(PolicyNet& net, const TorchBatch& b, const torch::Tensor& coef) {
  net->zero_grad();
  NetInputs in;
  in.images = b.images;
  in.state = b.state;
  in.grad_coef = coef;
  torch::mse_loss(net->forward(in).pred, b.action).backward();
  return {grads_of(net->vision_parameters()), grads_of(net->proprio_parameters()), grads_of(net->head_parameters())};
}

bool all_equal(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (!torch::equal(a[i], b[i])) return false;
  return true;
}

torch::Tensor flat(const std::vector<torch::Tensor>& ts) {
  std::vector<torch::Tensor> f;
  for (const auto& t : ts) f.push_back(t.detach().reshape({-1}));
  return torch::cat(f);
}

TrainOptions small_run(const std::string& out, Method m, Fusion f = Fusion::kConcat) {
  TrainOptions o;
  o.data = dataset_dir();
  o.out = out;
  o.model = tiny_config(m, f);
  o.epochs = 4;
  o.batch = 16;
  o.lr = 1e-3;
  o.seed = 3;
  o.threads = 1;
  o.loader_threads = 2;
  o.augment_shift = 1;
  o.progress = false;
  o.diag_batches = 1;
  return o;
}

// The five-observation history ending at sample i0, straight from the dataset (two cameras,
// 16x16 frames, as the synthetic dataset writes them).
Observation observation_at(const gap::trainer::Dataset& ds, int64_t i0) {
  Observation obs;
  obs.width = obs.height = 16;
  obs.images.resize(2);
  for (int64_t i = i0 - 4; i <= i0; ++i) {
    std::array<float, 7> st{};
    std::copy(ds.state() + i * 7, ds.state() + i * 7 + 7, st.begin());
    obs.states.push_back(st);
    for (size_t c = 0; c < 2; ++c)
      obs.images[c].emplace_back(ds.images(c) + i * 16 * 16 * 3, ds.images(c) + (i + 1) * 16 * 16 * 3);
  }
  return obs;
}

// Parameters stored in a checkpoint, in module order.
std::vector<torch::Tensor> checkpoint_params(const std::string& path) {
  const ModelConfig c = model_config_from_json(read_checkpoint_config(path));
  PolicyTrainer tr(c, 1e-3, 0.0, GapOptions{}, kCpu);
  tr.load_training_state(path);
  std::vector<torch::Tensor> ps;
  for (const auto& p : tr.net()->parameters()) ps.push_back(p.detach().clone());
  return ps;
}

}  // namespace

TEST_CASE("config: presets, JSON round trip, GAP formulas and schedule") {
  const ModelConfig paper = preset_config("paper");
  CHECK(paper.encoder == "resnet18");
  CHECK(paper.feature_dim == 512);
  CHECK(paper.d_model == 256);
  CHECK(paper.layers == 4);
  const ModelConfig small = preset_config("cpu-small");
  CHECK(small.layers == 4);
  CHECK_THROWS_AS(preset_config("huge"), std::invalid_argument);
  ModelConfig c = small;
  c.method = Method::kGap;
  c.fusion = Fusion::kFilm;
  c.cameras = {"front", "wrist"};
  c.state_mean = {1, 2, 3, 4, 5, 6, 7};
  const ModelConfig r = model_config_from_json(to_json(c));
  CHECK(to_json(r) == to_json(c));
  CHECK(r.method == Method::kGap);
  CHECK(r.fusion == Fusion::kFilm);

  GapOptions g;
  g.lambda = 0.3;
  g.formula = GapFormula::kEq5;
  CHECK(gap_coefficient(0.0, g) == Approx(0.3));
  CHECK(gap_coefficient(1.0, g) == Approx(0.0));
  g.formula = GapFormula::kLinear;
  CHECK(gap_coefficient(0.0, g) == Approx(1.0));
  CHECK(gap_coefficient(1.0, g) == Approx(0.7));
  // The schedule: active for the first 50% of the steps, then off for good.
  g.active_fraction = 0.5;
  int on = 0;
  for (int64_t s = 0; s < 100; ++s) on += gap_active(s, 100, g) ? 1 : 0;
  CHECK(on == 50);
  CHECK(gap_active(49, 100, g));
  CHECK_FALSE(gap_active(50, 100, g));
  CHECK_FALSE(gap_active(99, 100, g));
}

TEST_CASE("loader: deterministic batches, independent of threads and of the rank split") {
  gap::trainer::Dataset ds = gap::trainer::Dataset::open(dataset_dir());
  ModelConfig cfg = tiny_config(Method::kMask, Fusion::kConcat, 12);  // forces a resize 16 -> 12
  fit_data_config(ds, split_indices(ds, "train"), cfg);
  LoaderSpec s;
  s.model = cfg;
  s.global_batch = 8;
  s.shift = 2;
  s.mask = true;
  s.seed = 5;
  auto epoch_batches = [&](int threads, int world, int rank) {
    LoaderSpec x = s;
    x.threads = threads;
    x.world_size = world;
    x.rank = rank;
    BatchLoader l(ds, split_indices(ds, "train"), x);
    l.start_epoch(2);
    std::vector<HostBatch> out;
    HostBatch b;
    while (l.next(b)) out.push_back(b);
    return out;
  };
  const auto a = epoch_batches(0, 1, 0);
  const auto b = epoch_batches(3, 1, 0);
  const auto r0 = epoch_batches(2, 2, 0);
  const auto r1 = epoch_batches(2, 2, 1);
  REQUIRE(a.size() == b.size());
  REQUIRE(a.size() == r0.size());
  REQUIRE(!a.empty());
  for (size_t i = 0; i < a.size(); ++i) {
    CHECK(a[i].images == b[i].images);
    CHECK(a[i].state == b[i].state);
    CHECK(a[i].keep == b[i].keep);
    // Rank r holds the r-th half of the same global batch, augmentation included.
    std::vector<uint8_t> joined = r0[i].images;
    joined.insert(joined.end(), r1[i].images.begin(), r1[i].images.end());
    CHECK(joined == a[i].images);
    std::vector<float> keep = r0[i].keep;
    keep.insert(keep.end(), r1[i].keep.begin(), r1[i].keep.end());
    CHECK(keep == a[i].keep);
    CHECK(r0[i].global_rho_mean == a[i].global_rho_mean);
  }
  // Another epoch is shuffled differently.
  LoaderSpec x = s;
  x.threads = 0;
  BatchLoader l(ds, split_indices(ds, "train"), x);
  l.start_epoch(3);
  HostBatch e3;
  REQUIRE(l.next(e3));
  CHECK(e3.index != a[0].index);
  // History at an episode start repeats the first state; targets round-trip.
  const auto& ep = ds.episodes()[0];
  std::vector<float> target(static_cast<size_t>(cfg.horizon * 8)), back(target.size());
  to_target(ds.action() + ep.start * cfg.horizon * 8, ds.state() + ep.start * 7, ds.ee_quat() + ep.start * 4, cfg,
            target.data());
  to_action(target.data(), ds.state() + ep.start * 7, ds.ee_quat() + ep.start * 4, cfg, back.data());
  for (size_t k = 0; k < back.size(); ++k) CHECK(back[k] == Approx(ds.action()[ep.start * cfg.horizon * 8 + static_cast<int64_t>(k)]).margin(1e-5));
}

TEST_CASE("model: dense() and the encoder layer compute what torch::linear and libtorch's layer compute") {
  at::set_num_threads(1);
  torch::manual_seed(3);
  // dense(): the oneDNN path (>= 16 rows), the torch::linear path, 2-D and 3-D, values and gradients.
  for (const int64_t rows : {4, 40}) {
    const torch::Tensor x = torch::randn({rows, 3, 24}).requires_grad_();
    const torch::Tensor w = (torch::randn({10, 24}) * 0.2).requires_grad_();
    const torch::Tensor b = torch::randn({10}).requires_grad_();
    const torch::Tensor y = dense(x, w, b);
    const torch::Tensor ref = torch::matmul(x, w.t()) + b;
    CHECK(y.sizes() == ref.sizes());
    CHECK(torch::allclose(y, ref, 1e-5, 1e-5));
    const torch::Tensor g = torch::randn_like(ref);
    const auto gy = torch::autograd::grad({y}, {x, w, b}, {g});
    const auto gr = torch::autograd::grad({ref}, {x, w, b}, {g});
    for (size_t i = 0; i < 3; ++i) CHECK(torch::allclose(gy[i], gr[i], 1e-4, 1e-4));
    CHECK(torch::allclose(dense(x[0], w, b), torch::linear(x[0], w, b), 1e-5, 1e-5));
  }
  // TemporalTransformer: model.cpp's layer forward against libtorch's own, in train and eval
  // mode, without dropout (the two draw their dropout masks in another order); with dropout,
  // train mode is random and eval mode is not.
  ModelConfig c = tiny_config(Method::kGap, Fusion::kConcat);
  c.layers = 2;
  c.dropout = 0.0;
  TemporalTransformer tt(c);
  const torch::Tensor x = torch::randn({6, 5, c.d_model});
  torch::Tensor ref = x;
  for (const auto& kv : tt->named_children()) ref = kv.value()->as<torch::nn::TransformerEncoderLayer>()->forward(ref);
  for (const bool train : {true, false}) {
    tt->train(train);
    CHECK(torch::allclose(tt->forward(x), ref, 1e-5, 1e-5));
  }
  c.dropout = 0.5;
  TemporalTransformer td(c);
  td->train(true);
  const torch::Tensor a = td->forward(x), b = td->forward(x);
  CHECK_FALSE(torch::allclose(a, b));
  td->train(false);
  CHECK(torch::equal(td->forward(x), td->forward(x)));
}

TEST_CASE("GAP hook: proprioception-chunk gradients scale per sample, vision and head untouched") {
  at::set_num_threads(1);
  for (Fusion f : {Fusion::kConcat, Fusion::kSum, Fusion::kFilm}) {
    INFO("fusion " << to_string(f));
    torch::manual_seed(5);
    Fixture fx(tiny_config(Method::kGap, f));
    const TorchBatch b = fx.batch(8);
    PolicyNet net(fx.cfg);
    const Grads base = bc_grads(net, b, {});
    const torch::Tensor coef = torch::linspace(0.1, 1.0, 8);
    const Grads adj = bc_grads(net, b, coef);
    CHECK(all_equal(adj.vision, base.vision));
    CHECK(all_equal(adj.head, base.head));
    CHECK_FALSE(all_equal(adj.proprio, base.proprio));
    // Expected: sum_k c_k g_k with g_k sample k's contribution (one-hot coefficients).
    std::vector<torch::Tensor> expect, sum_onehot;  // separate storage: updated in place
    for (const auto& g : base.proprio) {
      expect.push_back(torch::zeros_like(g));
      sum_onehot.push_back(torch::zeros_like(g));
    }
    for (int k = 0; k < 8; ++k) {
      torch::Tensor e = torch::zeros({8});
      e[k] = 1.0;
      const Grads gk = bc_grads(net, b, e);
      for (size_t i = 0; i < expect.size(); ++i) {
        expect[i] += coef[k].item<float>() * gk.proprio[i];
        sum_onehot[i] += gk.proprio[i];
      }
    }
    for (size_t i = 0; i < expect.size(); ++i) {
      INFO("param " << i << " max diff " << (adj.proprio[i] - expect[i]).abs().max().item<double>() << " max "
                    << expect[i].abs().max().item<double>());
      CHECK(torch::allclose(adj.proprio[i], expect[i], 1e-4, 1e-7));
      CHECK(torch::allclose(base.proprio[i], sum_onehot[i], 1e-4, 1e-7));
    }
    // The training path uses exactly these coefficients.
    GapOptions g;
    PolicyTrainer tr(fx.cfg, 1e-3, 0.0, g, kCpu);
    const Grads via_coef = bc_grads(tr.net(), b, gap_coefficients(b, g));
    tr.forward_backward(b, /*gap_on=*/true);
    CHECK(all_equal(grads_of(tr.net()->proprio_parameters()), via_coef.proprio));
  }
}

TEST_CASE("GAP application modes each change the proprioception update under Adam") {
  at::set_num_threads(1);
  Fixture fx(tiny_config(Method::kGap, Fusion::kConcat));
  std::vector<TorchBatch> bs;
  for (int e = 0; e < 3; ++e) bs.push_back(fx.batch(16, e));
  struct Delta {
    torch::Tensor p1, v1, p3;  // after 1 step: proprio, vision; after 3 steps: proprio
  };
  auto run = [&](GapApply a, GapReduce r, bool on) {
    torch::manual_seed(7);
    GapOptions g;
    g.apply = a;
    g.reduce = r;
    PolicyTrainer tr(fx.cfg, 1e-3, 0.0, g, kCpu);
    const torch::Tensor p0 = flat(tr.net()->proprio_parameters()).clone();
    const torch::Tensor v0 = flat(tr.net()->vision_parameters()).clone();
    Delta d;
    tr.step(bs[0], on, nullptr);
    d.p1 = flat(tr.net()->proprio_parameters()) - p0;
    d.v1 = flat(tr.net()->vision_parameters()) - v0;
    tr.step(bs[1], on, nullptr);
    tr.step(bs[2], on, nullptr);
    d.p3 = flat(tr.net()->proprio_parameters()) - p0;
    return d;
  };
  auto rel = [](const torch::Tensor& a, const torch::Tensor& b) { return ((a - b).norm() / b.norm()).item<double>(); };
  const Delta none = run(GapApply::kGrad, GapReduce::kSample, false);
  const Delta grad_sample = run(GapApply::kGrad, GapReduce::kSample, true);
  const Delta grad_batch = run(GapApply::kGrad, GapReduce::kBatch, true);
  const Delta lr_batch = run(GapApply::kLr, GapReduce::kBatch, true);
  const Delta both = run(GapApply::kBoth, GapReduce::kSample, true);
  GapOptions g;
  const double cbar = gap_coefficient(bs[0].global_rho_mean, g);
  INFO("cbar " << cbar << " grad/sample " << rel(grad_sample.p3, none.p3) << " grad/batch(1 step) "
               << rel(grad_batch.p1, none.p1) << " lr " << rel(lr_batch.p3, none.p3) << " both "
               << rel(both.p3, none.p3));
  REQUIRE(cbar < 0.95);
  // Why both are offered: a constant factor on the gradient is mostly cancelled by Adam
  // (what survives comes from elements whose gradient is near Adam's eps) ...
  CHECK(rel(grad_batch.p1, none.p1) < 0.25 * (1.0 - cbar));
  // ... while a factor on the learning rate scales the first step exactly (up to the
  // rounding of p + update - p; updates are ~lr = 1e-3),
  INFO("lr-mode first step max deviation " << (lr_batch.p1 - none.p1 * cbar).abs().max().item<double>());
  CHECK(torch::allclose(lr_batch.p1, none.p1 * cbar, 1e-3, 1e-6));
  CHECK(torch::equal(lr_batch.v1, none.v1));  // and leaves the vision chunk alone.
  // Each mode measurably changes the proprioception update.
  CHECK(rel(grad_sample.p3, none.p3) > 1e-2);
  CHECK(rel(lr_batch.p3, none.p3) > 5e-2);
  CHECK(rel(both.p3, none.p3) > 5e-2);
  CHECK(rel(both.p3, grad_sample.p3) > 1e-2);
}

TEST_CASE("GAP schedule switches off after the configured fraction of training") {
  TrainOptions o = small_run(scratch("schedule") + "/ckpt.pt", Method::kGap);
  o.gap.apply = GapApply::kBoth;
  o.epochs = 4;
  o.gap.active_fraction = 0.5;
  const TrainSummary s = train_policy(o);
  REQUIRE(s.records.size() == 4);
  CHECK(s.records[0].gap_fraction == 1.0);
  CHECK(s.records[1].gap_fraction == 1.0);
  CHECK(s.records[2].gap_fraction == 0.0);
  CHECK(s.records[3].gap_fraction == 0.0);
  CHECK(s.records[0].lr_proprio < o.lr);
  CHECK(s.records[3].lr_proprio == Approx(o.lr));
  // Diagnostics: per-phase gradient norms of both chunks, JSONL and PNG written.
  CHECK(s.records[0].grad_vision_hi > 0);
  CHECK(s.records[0].grad_proprio_lo > 0);
  CHECK(s.records[0].n_hi + s.records[0].n_lo > 0);
  CHECK(s.records[0].val_loss > 0);
  std::ifstream j(o.out + ".jsonl");
  int lines = 0;
  for (std::string line; std::getline(j, line);) ++lines;
  CHECK(lines == 5);
  CHECK(fs::file_size(o.out + ".png") > 1000);
}

TEST_CASE("every method and fusion trains and its loss falls") {
  at::set_num_threads(1);
  for (Method m : {Method::kVision, Method::kConcat, Method::kGap, Method::kMask, Method::kAux}) {
    for (Fusion f : {Fusion::kConcat, Fusion::kSum, Fusion::kFilm}) {
      if (m == Method::kVision && f != Fusion::kConcat) continue;  // no fusion without proprioception
      INFO(to_string(m) << " / " << to_string(f));
      torch::manual_seed(3);
      Fixture fx(tiny_config(m, f));
      const TorchBatch b = fx.batch(16);
      PolicyTrainer tr(fx.cfg, 3e-3, 0.0, GapOptions{}, kCpu);
      const double first = tr.eval_loss(b);
      for (int i = 0; i < 25; ++i) {
        const StepLoss l = tr.step(b, /*gap_on=*/true, nullptr);
        if (m == Method::kAux) CHECK(l.aux >= 0.0);
      }
      const double last = tr.eval_loss(b);
      CHECK(last < 0.7 * first);
    }
  }
}

TEST_CASE("a tiny dataset can be overfit") {
  at::set_num_threads(1);
  torch::manual_seed(1);
  Fixture fx(tiny_config(Method::kConcat, Fusion::kConcat));
  const TorchBatch b = fx.batch(16);
  PolicyTrainer tr(fx.cfg, 3e-3, 0.0, GapOptions{}, kCpu);
  const double first = tr.eval_loss(b);
  for (int i = 0; i < 300; ++i) tr.step(b, false, nullptr);
  const double last = tr.eval_loss(b);
  INFO("loss " << first << " -> " << last);
  CHECK(last < 0.03 * first);
}

TEST_CASE("checkpoint save/load gives identical outputs") {
  TrainOptions o = small_run(scratch("ckpt") + "/ckpt.pt", Method::kGap, Fusion::kFilm);
  o.epochs = 1;
  // A (random) phase model file travels inside the checkpoint.
  gap::trainer::PhaseModel pm;
  pm.hidden = 2;
  pm.layers.resize(1);
  pm.layers[0].w_ih.assign(4 * 2 * 7, 0.1f);
  pm.layers[0].w_hh.assign(4 * 2 * 2, 0.2f);
  pm.layers[0].b_ih.assign(8, 0.f);
  pm.layers[0].b_hh.assign(8, 0.f);
  pm.head_w = {1.f, -1.f};
  pm.delta_mean.assign(7, 0.f);
  pm.delta_std.assign(7, 1.f);
  o.phase_model = scratch("ckpt") + "/phase_model.bin";
  pm.save(o.phase_model);
  train_policy(o);
  Policy p1 = Policy::load(o.out, "cpu", 1);
  Policy p2 = Policy::load(o.out, "cpu", 1);
  CHECK(p1.config().fusion == Fusion::kFilm);
  CHECK(p1.config().cameras.size() == 2);
  CHECK(p1.phases_json().find("synthetic") != std::string::npos);
  const auto loaded_pm = p1.load_phase_model();
  REQUIRE(loaded_pm.has_value());
  CHECK(loaded_pm->hidden == 2);
  CHECK(loaded_pm->head_w == pm.head_w);
  // An observation straight from the dataset (frames at the dataset's resolution).
  gap::trainer::Dataset ds = gap::trainer::Dataset::open(dataset_dir());
  const int64_t i0 = ds.episodes()[1].start + 6;
  const Observation obs = observation_at(ds, i0);
  const ActionChunk a1 = p1.act(obs), a2 = p2.act(obs), a1b = p1.act(obs);
  REQUIRE(a1.actions.size() == static_cast<size_t>(9 * 8));
  CHECK(a1.actions == a2.actions);
  CHECK(a1.actions == a1b.actions);
  // Same as the trained network evaluated on the loader's batch for that sample.
  const ModelConfig c = p1.config();
  PolicyTrainer tr(c, 1e-3, 0.0, GapOptions{}, kCpu);
  tr.load_training_state(o.out);
  LoaderSpec s;
  s.model = c;
  s.global_batch = 1;
  s.threads = 0;
  s.shuffle = false;
  s.drop_last = false;
  BatchLoader l(ds, {i0}, s);
  l.start_epoch(0);
  HostBatch hb;
  REQUIRE(l.next(hb));
  const TorchBatch tb = to_torch(hb, kCpu);
  torch::NoGradGuard ng;
  tr.net()->eval();
  NetInputs in;
  in.images = tb.images;
  in.state = tb.state;
  const torch::Tensor pred = tr.net()->forward(in).pred.contiguous();
  std::vector<float> expect(72);
  to_action(pred.data_ptr<float>(), ds.state() + i0 * 7, nullptr, c, expect.data());
  CHECK(a1.actions == expect);
  for (int l2 = 0; l2 < 9; ++l2) {
    float n2 = 0;
    for (int d = 3; d < 7; ++d) n2 += a1.actions[static_cast<size_t>(l2 * 8 + d)] * a1.actions[static_cast<size_t>(l2 * 8 + d)];
    CHECK(n2 == Approx(1.0f).margin(1e-5));
  }
  CHECK_THROWS(Policy::load(scratch("ckpt") + "/missing.pt"));
}

TEST_CASE("action frame relative_pose: targets relative to the current pose round-trip, train, and compose at act()") {
  at::set_num_threads(1);
  SyntheticSpec spec;
  spec.yaw_rate = 0.05;
  const std::string dir = make_synthetic_dataset(scratch("relpose-" + std::to_string(getpid())) + "/data", spec);
  gap::trainer::Dataset ds = gap::trainer::Dataset::open(dir);
  REQUIRE(ds.ee_quat() != nullptr);
  ModelConfig cfg = tiny_config(Method::kConcat, Fusion::kConcat);
  cfg.action_frame = ActionFrame::kRelativePose;
  fit_data_config(ds, split_indices(ds, "train"), cfg);
  const int L = cfg.horizon;
  std::vector<float> target(static_cast<size_t>(L * 8)), back(target.size()), raw(target.size());
  for (int64_t i = 0; i < ds.num_samples(); i += 7) {
    const float* chunk = ds.action() + i * L * 8;
    to_target(chunk, ds.state() + i * 7, ds.ee_quat() + i * 4, cfg, target.data());
    to_action(target.data(), ds.state() + i * 7, ds.ee_quat() + i * 4, cfg, back.data());
    for (int l = 0; l < L; ++l) {
      float dot = 0.f;
      for (int d = 0; d < 4; ++d) dot += back[static_cast<size_t>(l * 8 + 3 + d)] * chunk[l * 8 + 3 + d];
      CHECK(std::fabs(dot) == Approx(1.0).margin(1e-5));  // the same rotation
      for (int d = 0; d < 3; ++d) CHECK(back[static_cast<size_t>(l * 8 + d)] == Approx(chunk[l * 8 + d]).margin(1e-5));
    }
  }
  // Un-normalised, the relative rotation of step 0 is the yaw of one step: w = cos(0.025).
  ModelConfig plain = cfg;
  plain.action_mean.assign(8, 0.f);
  plain.action_std.assign(8, 1.f);
  to_target(ds.action() + 3 * L * 8, ds.state() + 3 * 7, ds.ee_quat() + 3 * 4, plain, raw.data());
  CHECK(raw[3] == Approx(std::cos(0.025)).margin(1e-5));
  CHECK(raw[6] == Approx(std::sin(0.025)).margin(1e-5));
  // A dataset without the current orientation cannot train this frame.
  {
    const std::string old_dir = scratch("relpose-old-" + std::to_string(getpid()));
    gap::trainer::DatasetWriter w(old_dir, {{"front", "CAMERA_FRONT", 4, 4}}, 1, 0.0, 1);
    gap::trainer::EpisodeData e;
    e.utime = {0};
    e.state = {{0, 0, 0, 0, 0, 0, 1}};
    e.action = {0, 0, 0, 1, 0, 0, 0, 1};
    e.expert_phase = {0};
    e.images = {std::vector<uint8_t>(48, 0)};
    w.add_episode(e);
    w.finish("");
    gap::trainer::Dataset old = gap::trainer::Dataset::open(old_dir);
    ModelConfig c2 = tiny_config(Method::kConcat, Fusion::kConcat);
    c2.action_frame = ActionFrame::kRelativePose;
    CHECK_THROWS_WITH(fit_data_config(old, {0}, c2), Catch::Contains("ee_quat"));
    fs::remove_all(old_dir);
  }
  // Trained and loaded, act() composes the predicted relative rotation with the
  // observation's orientation: q_target * conj(q_current) does not depend on q_current.
  TrainOptions o = small_run(scratch("relpose-ckpt") + "/ckpt.pt", Method::kConcat);
  o.data = dir;
  o.model.action_frame = ActionFrame::kRelativePose;
  o.epochs = 1;
  train_policy(o);
  Policy p = Policy::load(o.out, "cpu", 1);
  CHECK(p.config().action_frame == ActionFrame::kRelativePose);
  const int64_t i0 = ds.episodes()[0].start + 6;
  Observation obs = observation_at(ds, i0);
  auto relative = [](const float* q, const std::array<float, 4>& cur) {
    // q * conj(cur)
    const float b[4] = {cur[0], -cur[1], -cur[2], -cur[3]};
    return std::array<float, 4>{q[0] * b[0] - q[1] * b[1] - q[2] * b[2] - q[3] * b[3],
                                q[0] * b[1] + q[1] * b[0] + q[2] * b[3] - q[3] * b[2],
                                q[0] * b[2] - q[1] * b[3] + q[2] * b[0] + q[3] * b[1],
                                q[0] * b[3] + q[1] * b[2] - q[2] * b[1] + q[3] * b[0]};
  };
  obs.orientation = {std::cos(0.1f), 0.f, 0.f, std::sin(0.1f)};
  const ActionChunk a = p.act(obs);
  const auto ra = relative(a.actions.data() + 3, obs.orientation);
  obs.orientation = {std::cos(0.7f), std::sin(0.7f), 0.f, 0.f};
  const ActionChunk b = p.act(obs);
  const auto rb = relative(b.actions.data() + 3, obs.orientation);
  float dot = 0.f;
  for (size_t d = 0; d < 4; ++d) dot += ra[d] * rb[d];
  CHECK(std::fabs(dot) == Approx(1.0).margin(1e-5));
  CHECK(a.actions[3] != b.actions[3]);  // the absolute targets did change with the orientation
  fs::remove_all(fs::path(dir).parent_path());
}

TEST_CASE("resume equals uninterrupted training bit for bit") {
  const std::string dir = scratch("resume");
  TrainOptions a = small_run(dir + "/a.pt", Method::kGap);
  a.model.dropout = 0.1;  // exercises the restored RNG
  a.gap.apply = GapApply::kBoth;
  a.epochs = 3;
  a.gap.active_fraction = 0.5;  // switches off mid-run, after the interruption
  const TrainSummary full = train_policy(a);
  TrainOptions b = a;
  b.out = dir + "/b.pt";
  fs::remove(b.out);
  b.stop_after_epochs = 1;
  CHECK(train_policy(b).epochs_done == 1);
  b.stop_after_epochs = 0;
  b.resume = true;
  const TrainSummary resumed = train_policy(b);
  CHECK(resumed.epochs_done == 3);
  REQUIRE(resumed.records.size() == 3);
  for (size_t e = 0; e < 3; ++e) CHECK(resumed.records[e].train_loss == full.records[e].train_loss);
  CHECK(all_equal(checkpoint_params(a.out), checkpoint_params(b.out)));
}

TEST_CASE("two data-parallel processes on loopback equal one process with the same global batch") {
  const std::string dir = scratch("ddp");
  SyntheticSpec spec;
  spec.size = 24;
  const std::string data = make_synthetic_dataset(dir + "/data", spec);
  const std::string bin = std::string(GAP_BINARY_DIR) + "/bin/gap-train-policy";
  const std::string common = bin + " --data " + data + " --method gap --fusion concat --preset cpu-small" +
                             " --epochs 2 --max-steps-per-epoch 3 --seed 9 --threads 1 --loader-threads 1" +
                             " --no-progress --lr 1e-3";
  const int port = 20000 + static_cast<int>(getpid() % 20000);
  const std::string master = " --master 127.0.0.1:" + std::to_string(port);
  const std::string cmd =
      "cd " + dir + " && rm -f single.pt half.pt ddp.pt rc0 rc1 && " + common + " --batch 8 --out single.pt > single.log 2>&1 && " +
      common + " --batch 4 --out half.pt > half.log 2>&1 && " +
      "( (" + common + " --batch 8 --out ddp.pt --world-size 2 --rank 0" + master + " > r0.log 2>&1; echo $? > rc0) & " +
      "  (" + common + " --batch 8 --out ddp1.pt --world-size 2 --rank 1" + master + " > r1.log 2>&1; echo $? > rc1) & wait )";
  REQUIRE(std::system(cmd.c_str()) == 0);
  auto rc = [&](const char* f) {
    std::ifstream in(dir + "/" + f);
    int v = -1;
    in >> v;
    return v;
  };
  REQUIRE(rc("rc0") == 0);
  REQUIRE(rc("rc1") == 0);
  CHECK_FALSE(fs::exists(dir + "/ddp1.pt"));  // only rank 0 writes
  const auto single = checkpoint_params(dir + "/single.pt");
  const auto ddp = checkpoint_params(dir + "/ddp.pt");
  const auto half = checkpoint_params(dir + "/half.pt");
  const torch::Tensor s = flat(single), d = flat(ddp), h = flat(half);
  const double diff = (s - d).norm().item<double>();
  const double control = (s - h).norm().item<double>();
  const double frac = (s - d).abs().gt(1e-5).to(torch::kFloat64).mean().item<double>();
  INFO("|single - ddp| " << diff << " (max " << (s - d).abs().max().item<double>() << ", elements > 1e-5: "
                         << frac << "), |single - half batch| " << control);
  // Not bit-equal: the gradient sums run in another order (two halves, then allreduce), and
  // Adam turns a rounding-level difference of a near-zero gradient element into up to one
  // lr-sized step. So: the L2 distance is a small fraction of what a different batch
  // causes, and almost every element agrees to 1e-5.
  CHECK(diff < 0.02 * control);
  CHECK(frac < 0.01);
}

TEST_CASE("normalisation has physical floors, a binary gripper is snapped, round trip keeps it") {
  Fixture fx(tiny_config(Method::kConcat, Fusion::kConcat));
  const ModelConfig& c = fx.cfg;
  // theta is constant in the synthetic data: floored at 0.05 rad, not blown up from ~0.
  for (int d = 3; d < 6; ++d) CHECK(c.state_std[static_cast<size_t>(d)] == Approx(0.05f));
  for (int d = 3; d < 7; ++d) CHECK(c.action_std[static_cast<size_t>(d)] >= 0.025f);
  REQUIRE(c.gripper_levels.size() == 2);
  CHECK(c.gripper_levels[0] == 0.f);
  CHECK(c.gripper_levels[1] == 1.f);
  // A regressed 0.45 / 0.55 is an action of closed / open.
  std::vector<float> target(static_cast<size_t>(c.horizon * 8), 0.f);
  const float s[7] = {0, 0, 0.2f, 0, 0, 0, 1};
  std::vector<float> out(target.size());
  for (const auto& [g, want] : {std::pair<float, float>{0.45f, 0.f}, {0.55f, 1.f}, {0.02f, 0.f}, {0.98f, 1.f}}) {
    for (int l = 0; l < c.horizon; ++l)
      target[static_cast<size_t>(l * 8 + 7)] = (g - c.action_mean[7]) / c.action_std[7];
    to_action(target.data(), s, nullptr, c, out.data());
    for (int l = 0; l < c.horizon; ++l) CHECK(out[static_cast<size_t>(l * 8 + 7)] == want);
  }
  const ModelConfig back = model_config_from_json(to_json(c));
  CHECK(back.gripper_levels == c.gripper_levels);
  // A config without levels (older checkpoints, continuous grippers) is not snapped.
  ModelConfig plain = c;
  plain.gripper_levels.clear();
  for (int l = 0; l < c.horizon; ++l) target[static_cast<size_t>(l * 8 + 7)] = (0.45f - c.action_mean[7]) / c.action_std[7];
  to_action(target.data(), s, nullptr, plain, out.data());
  CHECK(out[7] == Approx(0.45f).margin(1e-5));
  CHECK(model_config_from_json(to_json(plain)).gripper_levels.empty());
}

TEST_CASE("augmentation shift scales with the network input by default") {
  ModelConfig c = preset_config("cpu-small");
  for (const auto& [side, px] : {std::pair<int, int>{32, 1}, {64, 3}, {96, 4}, {16, 1}}) {
    c.image_height = c.image_width = side;
    CHECK(effective_augment_shift(-1, c) == px);
    CHECK(effective_augment_shift(0, c) == 0);
    CHECK(effective_augment_shift(2, c) == 2);
  }
  CHECK(TrainOptions{}.augment_shift == -1);
}

TEST_CASE("method gap on a dataset without phase labels is refused, other methods train") {
  const std::string dir = scratch("nophases-" + std::to_string(getpid()));
  const std::string data = make_synthetic_dataset(dir + "/data", SyntheticSpec{});
  {  // as `gap-train dataset` leaves it: no "phases" section, rho all zeros
    std::ifstream in(data + "/manifest.json");
    nlohmann::json m = nlohmann::json::parse(in);
    m["phases"] = nullptr;
    std::ofstream(data + "/manifest.json") << m.dump();
  }
  TrainOptions o = small_run(dir + "/gap.pt", Method::kGap);
  o.data = data;
  o.epochs = 1;
  try {
    train_policy(o);
    FAIL("GAP trained without phase labels");
  } catch (const std::invalid_argument& e) {
    CHECK(std::string(e.what()).find("gap-train phases") != std::string::npos);
  }
  CHECK_FALSE(fs::exists(dir + "/gap.pt"));
  TrainOptions c = small_run(dir + "/concat.pt", Method::kConcat);
  c.data = data;
  c.epochs = 1;
  CHECK(train_policy(c).epochs_done == 1);
  fs::remove_all(dir);
}
