// The GAP ablations of issue 16 (docs/policy.md, "GAP ablations"): the rho sources (dataset,
// expert phase changes, constant), what each variant changes under Adam (the update
// measurements of the per-epoch diagnostics), and the linear probe of z_v. Tiny networks, fixed
// seeds, one thread.
// Torch first: glog (through torch) defines CHECK, which must give way to Catch's.
#include "model.hpp"
#include "trainer_impl.hpp"
#undef CHECK
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "gap/trainer_policy/loader.hpp"
#include "gap/trainer_policy/probe.hpp"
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
  const fs::path p = fs::path(GAP_BINARY_DIR) / "tests" / "trainer_ablation_scratch" / (name + "-" + std::to_string(getpid()));
  fs::create_directories(p);
  return p.string();
}

// A dataset per spec, removed at exit.
struct ScratchDataset {
  std::string dir;
  explicit ScratchDataset(const std::string& name, const SyntheticSpec& s) : dir(make_synthetic_dataset(scratch(name) + "/data", s)) {}
  ~ScratchDataset() {
    std::error_code ec;
    fs::remove_all(fs::path(dir).parent_path(), ec);
  }
};
const std::string& dataset_dir() {
  static const ScratchDataset ds("ds", SyntheticSpec{});
  return ds.dir;
}

// Training batches of a config fitted to the dataset, with GAP's rho from `g`.
struct Fixture {
  gap::trainer::Dataset ds = gap::trainer::Dataset::open(dataset_dir());
  ModelConfig cfg;
  explicit Fixture(ModelConfig c) : cfg(std::move(c)) { fit_data_config(ds, split_indices(ds, "train"), cfg); }
  TorchBatch batch(int n, int epoch, const GapOptions& g = {}) {
    LoaderSpec s;
    s.model = cfg;
    s.global_batch = n;
    s.threads = 0;
    s.seed = 11;
    if (g.rho != GapRho::kLstm) s.rho = std::make_shared<const std::vector<float>>(gap_rho_values(ds, g));
    BatchLoader l(ds, split_indices(ds, "train"), s);
    l.start_epoch(epoch);
    HostBatch hb;
    REQUIRE(l.next(hb));
    return to_torch(hb, kCpu);
  }
};

torch::Tensor flat(const std::vector<torch::Tensor>& ts) {
  std::vector<torch::Tensor> f;
  for (const auto& t : ts) f.push_back(t.detach().reshape({-1}));
  return torch::cat(f);
}
double rel(const torch::Tensor& a, const torch::Tensor& b) { return ((a - b).norm() / b.norm()).item<double>(); }

// A few training steps of one GAP variant from the same initialisation on the same batches.
struct Run {
  std::vector<StepLoss> steps;
  torch::Tensor proprio;  // parameters after the steps
  torch::Tensor moved;    // their displacement over the steps
  PhaseNorms on, off;     // phase_norms of the diagnostic batch with GAP on / off
};
Run run(const Fixture& fx, const GapOptions& g, bool gap_on, const std::vector<TorchBatch>& train, const TorchBatch& diag,
        double eps = 0.0) {
  torch::manual_seed(7);
  PolicyTrainer tr(fx.cfg, 1e-3, 0.0, g, kCpu);
  if (eps > 0)  // Adam's eps (default 1e-8) of every parameter group
    for (auto& group : tr.optimizer().param_groups()) static_cast<torch::optim::AdamOptions&>(group.options()).eps(eps);
  tr.set_measure_steps(true);
  Run r;
  const torch::Tensor p0 = flat(tr.net()->proprio_parameters()).clone();
  for (const auto& b : train) r.steps.push_back(tr.step(b, gap_on, nullptr));
  r.proprio = flat(tr.net()->proprio_parameters()).clone();
  r.moved = r.proprio - p0;
  r.on = tr.phase_norms(diag, true);
  r.off = tr.phase_norms(diag, false);
  return r;
}

TrainOptions small_run(const std::string& data, const std::string& out, Method m) {
  TrainOptions o;
  o.data = data;
  o.out = out;
  o.model = tiny_config(m, Fusion::kConcat);
  o.epochs = 2;
  o.batch = 16;
  o.lr = 1e-3;
  o.seed = 3;
  o.threads = 1;
  o.loader_threads = 1;
  o.progress = false;
  o.diag_batches = 1;
  return o;
}

nlohmann::json jsonl_line(const std::string& path, int line) {
  std::ifstream f(path);
  std::string s;
  for (int i = 0; i <= line; ++i) REQUIRE(std::getline(f, s));
  return nlohmann::json::parse(s);
}

}  // namespace

TEST_CASE("rho sources: the dataset's, the expert's phase changes and a constant give the expected coefficients") {
  const gap::trainer::Dataset ds = gap::trainer::Dataset::open(dataset_dir());
  const SyntheticSpec spec;
  const int T = spec.length, mid = T / 2;  // expert phase 0 for t <= mid, 1 after: the change is at k = mid + 1
  GapOptions g;
  REQUIRE(g.rho == GapRho::kLstm);  // the default: the dataset's rho.f32, as before
  const std::vector<float> lstm = gap_rho_values(ds, g);
  for (int64_t i = 0; i < ds.num_samples(); ++i) CHECK(lstm[static_cast<size_t>(i)] == ds.rho()[i]);
  g.rho = GapRho::kExpert;
  for (const int w : {0, 2, 3}) {
    g.expert_window = w;
    const std::vector<float> ex = gap_rho_values(ds, g);
    CHECK(ex == expert_transition_rho(ds, w));
    for (const auto& e : ds.episodes())
      for (int t = 0; t < e.length; ++t) {
        INFO("window " << w << " tick " << t);
        CHECK(ex[static_cast<size_t>(e.start + t)] == (std::abs(t - (mid + 1)) <= w ? 1.f : 0.f));
      }
  }
  CHECK(has_expert_switches(ds));
  g.rho = GapRho::kConstant;
  g.rho_value = 0.25;
  for (const float v : gap_rho_values(ds, g)) CHECK(v == 0.25f);

  // The loader carries the chosen rho and its batch mean; the diagnostics' reference stays the dataset's.
  Fixture fx(tiny_config(Method::kGap, Fusion::kConcat));
  for (const GapRho src : {GapRho::kLstm, GapRho::kExpert, GapRho::kConstant}) {
    INFO("rho " << to_string(src));
    GapOptions o;
    o.rho = src;
    o.rho_value = 0.25;
    const TorchBatch b = fx.batch(16, 1, o);
    const std::vector<float> want = gap_rho_values(ds, o);
    LoaderSpec s;  // the same batch's sample indices
    s.model = fx.cfg;
    s.global_batch = 16;
    s.threads = 0;
    s.seed = 11;
    BatchLoader l(ds, split_indices(ds, "train"), s);
    l.start_epoch(1);
    HostBatch hb;
    REQUIRE(l.next(hb));
    double mean = 0;
    for (int k = 0; k < 16; ++k) {
      const auto i = static_cast<size_t>(hb.index[static_cast<size_t>(k)]);
      CHECK(b.rho[k].item<float>() == want[i]);
      CHECK(b.ref_rho[k].item<float>() == ds.rho()[i]);
      mean += want[i];
    }
    CHECK(b.global_rho_mean == Approx(mean / 16));
    // GAP's per-sample coefficients: 1 - lambda rho (linear, the default), lambda (1 - rho) (eq5).
    const torch::Tensor c = gap_coefficients(b, o);
    for (int k = 0; k < 16; ++k) CHECK(c[k].item<float>() == Approx(1.0 - 0.3 * b.rho[k].item<float>()));
    o.formula = GapFormula::kEq5;
    const torch::Tensor c5 = gap_coefficients(b, o);
    for (int k = 0; k < 16; ++k) CHECK(c5[k].item<float>() == Approx(0.3 * (1.0 - b.rho[k].item<float>())));
    if (src == GapRho::kConstant) {
      CHECK(c[0].item<float>() == Approx(1.0 - 0.3 * 0.25));
      CHECK(b.global_rho_mean == Approx(0.25));
    }
  }
  // A dataset without expert phases has no expert transitions.
  SyntheticSpec none;
  none.expert_phases = false;
  const ScratchDataset unk("no-expert", none);
  const gap::trainer::Dataset du = gap::trainer::Dataset::open(unk.dir);
  CHECK_FALSE(has_expert_switches(du));
  for (const float v : expert_transition_rho(du, 2)) CHECK(v == 0.f);
}

TEST_CASE("rho sources in training: refused without their labels, trained with them, recorded in the header") {
  at::set_num_threads(1);
  // No `gap-train phases` (rho 0, no "phases"), expert phases known.
  SyntheticSpec sp;
  sp.phase_labels = false;
  const ScratchDataset nolabels("no-phases", sp);
  const std::string dir = fs::path(nolabels.dir).parent_path().string();
  TrainOptions o = small_run(nolabels.dir, dir + "/lstm.pt", Method::kGap);
  CHECK_THROWS_AS(train_policy(o), std::invalid_argument);  // --gap-rho lstm needs the labels
  for (const GapRho src : {GapRho::kExpert, GapRho::kConstant}) {
    INFO(to_string(src));
    o.gap.rho = src;
    o.out = dir + "/" + to_string(src) + ".pt";
    o.epochs = 1;
    CHECK(train_policy(o).epochs_done == 1);
    const nlohmann::json h = jsonl_line(o.out + ".jsonl", 0);
    CHECK(h.at("options").at("gap").at("rho") == to_string(src));
    CHECK(h.at("diag_split") == "expert");  // no dataset rho: the expert indicator splits the diagnostics
    const nlohmann::json r = jsonl_line(o.out + ".jsonl", 1);
    CHECK(r.at("n_hi").get<int64_t>() > 0);
    CHECK(r.at("n_lo").get<int64_t>() > 0);
  }
  // --diag-rho dataset needs the labels; --diag-rho expert splits by expert phase changes anyway.
  o.gap.rho = GapRho::kConstant;
  o.diag_rho = "dataset";
  CHECK_THROWS_AS(train_policy(o), std::invalid_argument);
  const std::string lab = fs::path(dataset_dir()).string();
  TrainOptions de = small_run(lab, dir + "/diag-expert.pt", Method::kConcat);
  de.epochs = 1;
  de.diag_rho = "expert";
  train_policy(de);
  CHECK(jsonl_line(de.out + ".jsonl", 0).at("diag_split") == "expert");
  const nlohmann::json r = jsonl_line(de.out + ".jsonl", 1);
  CHECK(r.at("n_hi").get<int64_t>() > 0);
  CHECK(r.at("n_hi").get<int64_t>() < r.at("n_lo").get<int64_t>());  // 5 of 24 ticks per episode
  // Without expert phases, --gap-rho expert is refused too.
  SyntheticSpec sn;
  sn.expert_phases = false;
  const ScratchDataset noexpert("no-expert-train", sn);
  o = small_run(noexpert.dir, dir + "/noexpert.pt", Method::kGap);
  o.gap.rho = GapRho::kExpert;
  try {
    train_policy(o);
    FAIL("--gap-rho expert trained without expert phases");
  } catch (const std::invalid_argument& e) {
    CHECK(std::string(e.what()).find("expert phase") != std::string::npos);
  }
}

TEST_CASE("under Adam a constant factor on the gradient changes nothing, on the learning rate it scales the step") {
  at::set_num_threads(1);
  Fixture fx(tiny_config(Method::kGap, Fusion::kConcat));
  GapOptions g;
  g.rho = GapRho::kConstant;
  g.rho_value = 0.8;  // every coefficient c0 = 1 - 0.3 * 0.8 = 0.76
  const double c0 = 1.0 - 0.3 * 0.8;
  std::vector<TorchBatch> const_train;
  for (int e = 0; e < 4; ++e) const_train.push_back(fx.batch(16, e, g));
  const TorchBatch const_diag = fx.batch(32, 9, g);
  const Run none = run(fx, g, false, const_train, const_diag);
  g.apply = GapApply::kGrad;
  const Run grad = run(fx, g, true, const_train, const_diag);
  g.apply = GapApply::kLr;
  const Run lr = run(fx, g, true, const_train, const_diag);
  for (size_t s = 0; s < none.steps.size(); ++s) {
    INFO("step " << s << " |d proprio| none " << none.steps[s].step_proprio << " grad " << grad.steps[s].step_proprio
                 << " lr " << lr.steps[s].step_proprio);
    REQUIRE(none.steps[s].step_proprio > 0);
    REQUIRE(none.steps[s].step_vision > 0);
    // m / sqrt(v) does not see a constant factor on g (only through Adam's eps): the step is
    // the same, the trajectory too.
    CHECK(grad.steps[s].step_proprio / none.steps[s].step_proprio == Approx(1.0).margin(1e-2));
    CHECK(grad.steps[s].step_vision / none.steps[s].step_vision == Approx(1.0).margin(1e-2));
    // The learning rate scales the step by c0 (exactly at the first step, then up to the
    // small drift of the parameters).
    CHECK(lr.steps[s].step_proprio / none.steps[s].step_proprio == Approx(c0).margin(s == 0 ? 1e-3 : 2e-2));
  }
  CHECK(torch::equal(torch::tensor(lr.steps[0].step_vision), torch::tensor(none.steps[0].step_vision)));
  CHECK(rel(grad.proprio, none.proprio) < 1e-2);
  // The update measurement (the part of the Adam step each group's gradient makes) says the
  // same: trained with the constant on the gradient, Adam's moments carry it and the update
  // equals the unadjusted one's; on the learning rate the update is smaller, transitions or not.
  for (const bool hi : {true, false}) {
    INFO((hi ? "transitions" : "rest"));
    const double n = hi ? none.off.adam_proprio_hi : none.off.adam_proprio_lo;
    const double gr = hi ? grad.on.adam_proprio_hi : grad.on.adam_proprio_lo;
    const double l_on = hi ? lr.on.adam_proprio_hi : lr.on.adam_proprio_lo;
    const double l_off = hi ? lr.off.adam_proprio_hi : lr.off.adam_proprio_lo;
    REQUIRE(n > 0);
    CHECK(gr / n == Approx(1.0).margin(2e-2));
    CHECK(l_on / l_off == Approx(c0).epsilon(1e-4));  // linear in the learning rate, at one state
    CHECK(l_on / n < 1.0 - 0.5 * (1.0 - c0));
    // At one state, a factor c0 on the gradient alone (Adam's moments not yet carrying it) shrinks
    // the update by less than c0: the fresh gradient also enters the second moment.
    const double g_on = hi ? grad.on.adam_proprio_hi : grad.on.adam_proprio_lo;
    const double g_off = hi ? grad.off.adam_proprio_hi : grad.off.adam_proprio_lo;
    CHECK(g_on / g_off > c0);
    CHECK(g_on / g_off < 1.0);
  }
  CHECK(grad.on.adam_vision_hi == grad.off.adam_vision_hi);
  CHECK(grad.on.proprio_hi == grad.off.proprio_hi);  // the gradient norms stay those of the plain BC loss

  // Hence eq5's lambda (1 - rho) with per-sample gradient scaling: lambda is a constant factor
  // (for lambda <= 1, where the clamp does not act) and the lambda ablation changes nothing.
  std::vector<TorchBatch> train;
  for (int e = 0; e < 4; ++e) train.push_back(fx.batch(16, e));
  const TorchBatch diag = fx.batch(32, 9);
  // Scaled by lambda = 0.3 vs 0.9 with eq5 (relative weights 1 - rho either way) or linear
  // (relative weights 1 - lambda rho: lambda sets the contrast). Returned: the relative change
  // of the proprioception displacement over 4 steps, and the share of its elements that moved
  // differently by more than 1e-6 (steps are ~lr = 1e-3).
  auto lambda_change = [&](GapFormula f, double eps) {
    GapOptions o;
    o.formula = f;
    o.lambda = 0.3;
    const Run a = run(fx, o, true, train, diag, eps);
    o.lambda = 0.9;
    const Run b = run(fx, o, true, train, diag, eps);
    const double share = ((a.moved - b.moved).abs() > 1e-6).to(torch::kDouble).mean().item<double>();
    return std::pair{rel(a.moved, b.moved), share};
  };
  const auto [eq5_exact, eq5_exact_share] = lambda_change(GapFormula::kEq5, 1e-16);
  const auto [eq5, eq5_share] = lambda_change(GapFormula::kEq5, 0.0);
  const auto [lin, lin_share] = lambda_change(GapFormula::kLinear, 0.0);
  INFO("lambda 0.3 vs 0.9, relative change of the proprioception displacement (elements changed): eq5 "
       << eq5 << " (" << eq5_share << "), with eps 1e-16 " << eq5_exact << " (" << eq5_exact_share << "); linear " << lin
       << " (" << lin_share << ")");
  // Without eps, nothing is left of eq5's lambda but the elements whose gradient is rounding
  // noise (the attention's key bias: scores shift by the same q.b for every key, softmax does
  // not see it, its true gradient is 0), whose noise Adam blows up to +-lr either way ...
  CHECK(eq5_exact_share < 0.01);
  // ... with Adam's eps (1e-8) it also reaches elements whose gradients are that small; linear's
  // lambda changes the per-sample weights, hence nearly every element's update.
  CHECK(eq5 < 0.5 * lin);
  CHECK(lin_share > 0.5);
}

TEST_CASE("per-sample GAP shrinks the proprioception update at transitions relative to the rest, batch and lr do not") {
  at::set_num_threads(1);
  Fixture fx(tiny_config(Method::kGap, Fusion::kConcat));
  std::vector<TorchBatch> train;
  for (int e = 0; e < 4; ++e) train.push_back(fx.batch(16, e));
  const TorchBatch diag = fx.batch(32, 9);
  GapOptions g;
  const torch::Tensor c = gap_coefficients(diag, g);
  const torch::Tensor hi = diag.ref_rho > 0.5;
  REQUIRE(hi.any().item<bool>());
  REQUIRE((~hi).any().item<bool>());
  const double c_hi = c.masked_select(hi).mean().item<double>(), c_lo = c.masked_select(~hi).mean().item<double>();
  INFO("mean coefficient at transitions " << c_hi << ", elsewhere " << c_lo);
  REQUIRE(c_hi < c_lo - 0.1);
  auto ratio = [](const PhaseNorms& p) { return p.adam_proprio_hi / p.adam_proprio_lo; };

  const Run none = run(fx, g, false, train, diag);
  const Run sample = run(fx, g, true, train, diag);
  g.reduce = GapReduce::kBatch;
  const Run batch = run(fx, g, true, train, diag);
  g.reduce = GapReduce::kSample;
  g.apply = GapApply::kLr;
  const Run lr = run(fx, g, true, train, diag);
  g.apply = GapApply::kGrad;
  g.formula = GapFormula::kEq5;
  const Run eq5 = run(fx, g, true, train, diag);
  INFO("hi/lo update ratio: none " << ratio(none.off) << " sample " << ratio(sample.on) << " batch " << ratio(batch.on)
                                   << " lr " << ratio(lr.on) << " eq5 " << ratio(eq5.on));
  // At one state, the hook shrinks the transitions' part of the step (coefficients c_hi) and
  // leaves the rest's (c ~ 1) about as it was; by less than c_hi, since the fresh gradient also
  // enters Adam's second moment.
  const double s_hi = sample.on.adam_proprio_hi / sample.off.adam_proprio_hi;
  const double s_lo = sample.on.adam_proprio_lo / sample.off.adam_proprio_lo;
  INFO("same state: transitions x" << s_hi << ", rest x" << s_lo);
  CHECK(s_hi > c_hi);
  CHECK(s_hi < s_lo - 0.05);
  CHECK(s_lo == Approx(1.0).margin(0.03));
  // Trained that way, Adam's moments carry the mean level, but the contrast survives: the
  // transition / rest ratio of the update is smaller than concat's; eq5's lambda (1 - rho)
  // (relative weight 1 - rho) much more so.
  CHECK(ratio(sample.on) / ratio(none.off) < 0.97);
  CHECK(ratio(eq5.on) / ratio(none.off) < ratio(sample.on) / ratio(none.off) - 0.1);
  // One coefficient for the whole batch (reduce batch, or the learning rate): at one state
  // the same factor on both groups (exact for the learning rate) ...
  const double b_hi = batch.on.adam_proprio_hi / batch.off.adam_proprio_hi;
  const double b_lo = batch.on.adam_proprio_lo / batch.off.adam_proprio_lo;
  CHECK(b_hi == Approx(b_lo).margin(0.01));
  CHECK(b_hi < 1.0);
  const double cbar = gap_coefficient(diag.global_rho_mean, GapOptions{});
  CHECK(lr.on.adam_proprio_hi / lr.off.adam_proprio_hi == Approx(cbar).epsilon(1e-4));
  CHECK(lr.on.adam_proprio_lo / lr.off.adam_proprio_lo == Approx(cbar).epsilon(1e-4));
  // ... and trained with it, the transition / rest ratio stays concat's: no contrast.
  CHECK(ratio(batch.on) / ratio(none.off) == Approx(1.0).margin(0.03));
  CHECK(ratio(lr.on) / ratio(none.off) == Approx(1.0).margin(0.03));
  // The vision chunk's part of the step is not adjusted by any variant (its gradient is GAP-free).
  CHECK(sample.on.adam_vision_hi == sample.off.adam_vision_hi);
}

TEST_CASE("the epoch records hold the update measurements for every method") {
  at::set_num_threads(1);
  const std::string dir = scratch("records");
  for (const Method m : {Method::kConcat, Method::kGap, Method::kVision}) {
    INFO(to_string(m));
    TrainOptions o = small_run(dataset_dir(), dir + "/" + to_string(m) + ".pt", m);
    const TrainSummary s = train_policy(o);
    REQUIRE(s.records.size() == 2);
    const nlohmann::json r = jsonl_line(o.out + ".jsonl", 2);
    CHECK(jsonl_line(o.out + ".jsonl", 0).at("diag_split") == "dataset");
    for (const auto* k : {"step_vision", "adam_vision_hi", "adam_vision_lo", "grad_vision_hi", "grad_vision_lo"})
      CHECK(r.at(k).get<double>() > 0);
    for (const auto* k : {"step_proprio", "adam_proprio_hi", "adam_proprio_lo", "grad_proprio_hi", "grad_proprio_lo"}) {
      INFO(k);
      if (m == Method::kVision)
        CHECK(r.at(k).get<double>() == -1);
      else
        CHECK(r.at(k).get<double>() > 0);
    }
    // Steps are split by their batch's share of transitions; every step is in one of the two.
    CHECK((r.at("step_vision_hi").get<double>() > 0 || r.at("step_vision_lo").get<double>() > 0));
    CHECK(s.records[1].step_vision == Approx(r.at("step_vision").get<double>()));
    // A few updates of size ~lr per element: the step norm is of the order of lr sqrt(#params).
    CHECK(r.at("step_vision").get<double>() < 1.0);
  }
  // Records written before these fields existed read back with -1 (resume of an old checkpoint).
  fs::remove_all(dir);
}

TEST_CASE("the linear probe: ridge recovers a linear map, R^2 is 1 for it and ~0 for noise, run_probe on a checkpoint") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> nd(0.0, 1.0);
  const int64_t n = 400;
  const int d = 6, k = 2;
  std::vector<float> x(static_cast<size_t>(n * d));
  for (auto& v : x) v = static_cast<float>(nd(rng) * 3.0 + 1.0);
  // y0 = 2 x0 - x3 + 0.5, y1 = 0.1 x5 - 4 (+ tiny noise); a noise column for the null check.
  std::vector<double> y(static_cast<size_t>(n * k)), noise(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const float* r = x.data() + i * d;
    y[static_cast<size_t>(i * k)] = 2.0 * r[0] - r[3] + 0.5 + 1e-4 * nd(rng);
    y[static_cast<size_t>(i * k + 1)] = 0.1 * r[5] - 4.0 + 1e-4 * nd(rng);
    noise[static_cast<size_t>(i)] = nd(rng);
  }
  const int64_t nf = 300, ne = n - nf;
  const std::vector<float> xf(x.begin(), x.begin() + nf * d), xe(x.begin() + nf * d, x.end());
  const std::vector<double> yf(y.begin(), y.begin() + nf * k), ye(y.begin() + nf * k, y.end());
  const RidgeModel m = fit_ridge(xf, yf, nf, d, k, 1e-6);
  const std::vector<double> r2 = r_squared(ye, ridge_predict(m, xe, ne), ne, k);
  CHECK(r2[0] > 0.99999);
  CHECK(r2[1] > 0.9999);
  // The weights, back in the raw feature units.
  CHECK(m.weights[0 * k + 0] / m.scale[0] == Approx(2.0).epsilon(1e-3));
  CHECK(m.weights[3 * k + 0] / m.scale[3] == Approx(-1.0).epsilon(1e-3));
  CHECK(std::abs(m.weights[1 * k + 0] / m.scale[1]) < 1e-3);
  CHECK(m.weights[5 * k + 1] / m.scale[5] == Approx(0.1).epsilon(1e-2));
  const RidgeModel mn = fit_ridge(xf, std::vector<double>(noise.begin(), noise.begin() + nf), nf, d, 1, 1e-3);
  const double r2n = r_squared(std::vector<double>(noise.begin() + nf, noise.end()), ridge_predict(mn, xe, ne), ne, 1)[0];
  CHECK(r2n < 0.05);
  CHECK(r2n > -0.2);
  CHECK(std::isnan(r_squared({1.0, 1.0, 1.0}, {1.0, 2.0, 0.0}, 3, 1)[0]));  // constant target: undefined
  CHECK_THROWS_AS(fit_ridge(xf, yf, nf, d + 1, k, 1e-3), std::invalid_argument);

  // End to end on a checkpoint: tool position and phase are scored, the object needs logs.
  at::set_num_threads(1);
  const std::string dir = scratch("probe");
  TrainOptions o = small_run(dataset_dir(), dir + "/concat.pt", Method::kConcat);
  o.epochs = 1;
  train_policy(o);
  ProbeOptions po;
  po.policy = o.out;
  po.data = dataset_dir();
  po.threads = 1;
  const nlohmann::json j = nlohmann::json::parse(run_probe(po));
  CHECK(j.at("method") == "concat");
  CHECK(j.at("features") == o.model.d_model);
  CHECK(j.at("samples").at("fit").get<int64_t>() + j.at("samples").at("eval").get<int64_t>() ==
        gap::trainer::Dataset::open(dataset_dir()).num_samples());
  const auto& t = j.at("targets");
  CHECK(t.at("tool_position").at("r2").size() == 3);
  CHECK(t.at("tool_position").at("fit_r2_mean").get<double>() > 0.0);
  CHECK(t.at("phase").at("accuracy").get<double>() >= 0.0);
  CHECK(t.at("phase").at("dims").size() == 2);
  CHECK(t.at("object_position").contains("skipped"));  // the synthetic dataset has no source logs
  fs::remove_all(dir);
}
