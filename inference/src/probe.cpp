// Linear probing of the frozen visual branch (probe.hpp). libtorch: part of gap::inference_torch.
#include "gap/inference/probe.hpp"

#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "gap/trainer_policy/policy.hpp"

namespace gap::inference {

namespace {

namespace tp = gap::trainer_policy;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// MSE of `pred` vs `target` ([N][L*8]), overall and by kind of dimension.
ProbeMse mse_of(const torch::Tensor& pred, const torch::Tensor& target) {
  const torch::Tensor per_dim = (pred - target).pow(2).mean(0).to(torch::kFloat64).contiguous();  // [L*8]
  const double* e = per_dim.data_ptr<double>();
  const int64_t D = per_dim.numel();
  ProbeMse m;
  double sum = 0, pos = 0, ori = 0, grip = 0;
  int64_t npos = 0, nori = 0, ngrip = 0;
  for (int64_t i = 0; i < D; ++i) {
    sum += e[i];
    const int64_t k = i % 8;
    if (k < 3) {
      pos += e[i];
      ++npos;
    } else if (k < 7) {
      ori += e[i];
      ++nori;
    } else {
      grip += e[i];
      ++ngrip;
    }
  }
  m.all = D > 0 ? sum / static_cast<double>(D) : 0.0;
  m.position = npos > 0 ? pos / static_cast<double>(npos) : 0.0;
  m.orientation = nori > 0 ? ori / static_cast<double>(nori) : 0.0;
  m.gripper = ngrip > 0 ? grip / static_cast<double>(ngrip) : 0.0;
  return m;
}

torch::Tensor as_tensor(std::vector<float>& v, int64_t n, int64_t d) {
  if (static_cast<int64_t>(v.size()) != n * d) throw std::logic_error("probe: feature array of the wrong size");
  return torch::from_blob(v.data(), {n, d}, torch::kFloat32).clone();
}

torch::nn::Sequential make_head(const std::string& kind, int64_t in, int64_t hidden, int64_t out) {
  namespace nn = torch::nn;
  if (kind == "linear") return nn::Sequential(nn::Linear(in, out));
  return nn::Sequential(nn::Linear(in, hidden), nn::ReLU(), nn::Linear(hidden, hidden), nn::ReLU(),
                        nn::Linear(hidden, out));
}

ProbeRun train_probe(const std::string& name, const ProbeOptions& o, int64_t hidden, torch::Tensor xtr,
                     const torch::Tensor& ytr, torch::Tensor xva, const torch::Tensor& yva, torch::Tensor xev,
                     const torch::Tensor& yev, double baseline, void (*log)(const char*)) {
  ProbeRun run;
  run.features = name;
  run.dim = static_cast<int>(xtr.size(1));
  // Standardise with the train split's statistics (an affine map: the probe's capacity is
  // unchanged, the optimisation is better conditioned).
  const torch::Tensor mean = xtr.mean({0}, true);
  const torch::Tensor stdv = xtr.std({0}, /*unbiased=*/false, true).clamp_min(1e-6);
  xtr = (xtr - mean) / stdv;
  xva = (xva - mean) / stdv;
  if (xev.defined()) xev = (xev - mean) / stdv;
  torch::manual_seed(o.seed);
  torch::nn::Sequential head = make_head(o.head, xtr.size(1), hidden, ytr.size(1));
  torch::optim::Adam opt(head->parameters(), torch::optim::AdamOptions(o.lr).weight_decay(o.weight_decay));
  const int64_t n = xtr.size(0);
  for (int e = 0; e < o.epochs; ++e) {
    head->train();
    const torch::Tensor perm = torch::randperm(n, torch::kLong);
    double sum = 0.0;
    int64_t batches = 0;
    for (int64_t b = 0; b < n; b += o.batch) {
      const torch::Tensor idx = perm.slice(0, b, std::min<int64_t>(n, b + o.batch));
      const torch::Tensor loss = torch::mse_loss(head->forward(xtr.index_select(0, idx)), ytr.index_select(0, idx));
      opt.zero_grad();
      loss.backward();
      opt.step();
      sum += loss.item<double>();
      ++batches;
    }
    run.train_loss.push_back(sum / static_cast<double>(std::max<int64_t>(1, batches)));
    torch::NoGradGuard ng;
    head->eval();
    run.val_mse.push_back(mse_of(head->forward(xva), yva).all);
    if (log != nullptr && (e == 0 || e + 1 == o.epochs || (e + 1) % 10 == 0)) {
      char line[160];
      std::snprintf(line, sizeof(line), "probe %s: epoch %d/%d train loss %.4f val mse %.4f", name.c_str(), e + 1,
                    o.epochs, run.train_loss.back(), run.val_mse.back());
      log(line);
    }
  }
  torch::NoGradGuard ng;
  head->eval();
  run.train = mse_of(head->forward(xtr), ytr);
  run.val = mse_of(head->forward(xva), yva);
  run.val_r2 = baseline > 0 ? 1.0 - run.val.all / baseline : 0.0;
  if (xev.defined()) run.eval = mse_of(head->forward(xev), yev);
  return run;
}

nlohmann::json mse_json(const ProbeMse& m) {
  return {{"all", m.all}, {"position", m.position}, {"orientation", m.orientation}, {"gripper", m.gripper}};
}

std::string hex(uint64_t v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%016" PRIx64, v);
  return buf;
}

}  // namespace

ProbeResult run_probe(const ProbeOptions& o, void (*log)(const char*)) {
  if (o.head != "linear" && o.head != "mlp") throw std::invalid_argument("probe: head must be linear or mlp");
  if (o.epochs < 1 || o.batch < 1 || o.feature_batch < 1) throw std::invalid_argument("probe: epochs and batches must be >= 1");
  if (!(o.lr > 0.0) || !(o.weight_decay >= 0.0)) throw std::invalid_argument("probe: lr must be > 0, weight decay >= 0");
  ProbeResult r;
  r.options = o;
  tp::Policy policy = tp::Policy::load(o.policy, o.device, o.threads);
  const tp::ModelConfig& c = policy.config();
  r.policy_method = tp::to_string(c.method);
  r.policy_fusion = tp::to_string(c.fusion);
  r.preset = c.preset;
  const gap::trainer::Dataset ds = gap::trainer::Dataset::open(o.data);
  const std::vector<int64_t> train = tp::split_indices(ds, "train"), val = tp::split_indices(ds, "val");
  if (train.empty()) throw std::runtime_error(o.data + ": no samples in the train split");
  if (val.empty()) throw std::runtime_error(o.data + ": no samples in the val split");
  r.train_samples = static_cast<int64_t>(train.size());
  r.val_samples = static_cast<int64_t>(val.size());
  r.weights_digest_before = policy.weights_digest();

  auto t0 = std::chrono::steady_clock::now();
  tp::Features ftr = policy.features(ds, train, o.feature_batch);
  tp::Features fva = policy.features(ds, val, o.feature_batch);
  r.target_dim = ftr.target_dim;
  tp::Features fev;
  if (!o.eval_data.empty()) {
    const gap::trainer::Dataset eds = gap::trainer::Dataset::open(o.eval_data);
    std::vector<int64_t> all(static_cast<size_t>(eds.num_samples()));
    for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int64_t>(i);
    if (all.empty()) throw std::runtime_error(o.eval_data + ": no samples");
    fev = policy.features(eds, all, o.feature_batch);
    r.eval_samples = fev.samples;
  }
  r.extract_s = seconds_since(t0);
  if (log != nullptr) {
    char line[160];
    std::snprintf(line, sizeof(line), "features of %lld train and %lld val samples in %.1f s",
                  static_cast<long long>(r.train_samples), static_cast<long long>(r.val_samples), r.extract_s);
    log(line);
  }

  t0 = std::chrono::steady_clock::now();
  const int64_t ntr = ftr.samples, nva = fva.samples, D = ftr.target_dim;
  const torch::Tensor ytr = as_tensor(ftr.target, ntr, D), yva = as_tensor(fva.target, nva, D);
  r.baseline_val = mse_of(ytr.mean({0}, true).expand({nva, D}), yva);
  r.policy_val = mse_of(as_tensor(fva.prediction, nva, D), yva);
  const int64_t nev = fev.samples;
  torch::Tensor yev, xev_v, xev_s;
  if (nev > 0) {
    yev = as_tensor(fev.target, nev, D);
    r.baseline_eval = mse_of(ytr.mean({0}, true).expand({nev, D}), yev);
    r.policy_eval = mse_of(as_tensor(fev.prediction, nev, D), yev);
    xev_v = as_tensor(fev.vision, nev, fev.vision_dim);
    if (fev.proprio_dim > 0) xev_s = as_tensor(fev.proprio, nev, fev.proprio_dim);
  }
  r.runs.push_back(train_probe("vision", o, c.head_hidden, as_tensor(ftr.vision, ntr, ftr.vision_dim), ytr,
                               as_tensor(fva.vision, nva, fva.vision_dim), yva, xev_v, yev, r.baseline_val.all, log));
  if (o.proprio && ftr.proprio_dim > 0)
    r.runs.push_back(train_probe("proprio", o, c.head_hidden, as_tensor(ftr.proprio, ntr, ftr.proprio_dim), ytr,
                                 as_tensor(fva.proprio, nva, fva.proprio_dim), yva, xev_s, yev, r.baseline_val.all,
                                 log));
  r.train_s = seconds_since(t0);
  r.weights_digest_after = policy.weights_digest();
  return r;
}

std::string probe_json(const ProbeResult& r) {
  nlohmann::json j;
  const ProbeOptions& o = r.options;
  j["policy"] = o.policy;
  j["data"] = o.data;
  j["head"] = o.head;
  j["epochs"] = o.epochs;
  j["batch"] = o.batch;
  j["lr"] = o.lr;
  j["weight_decay"] = o.weight_decay;
  j["seed"] = o.seed;
  j["policy_method"] = r.policy_method;
  j["policy_fusion"] = r.policy_fusion;
  j["preset"] = r.preset;
  j["train_samples"] = r.train_samples;
  j["val_samples"] = r.val_samples;
  j["target_dim"] = r.target_dim;
  j["baseline_val_mse"] = mse_json(r.baseline_val);
  j["policy_val_mse"] = mse_json(r.policy_val);
  const bool ev = r.eval_samples > 0;
  if (ev) {
    j["eval_data"] = o.eval_data;
    j["eval_samples"] = r.eval_samples;
    j["baseline_eval_mse"] = mse_json(r.baseline_eval);
    j["policy_eval_mse"] = mse_json(r.policy_eval);
  }
  j["probes"] = nlohmann::json::array();
  for (const auto& p : r.runs) {
    nlohmann::json q = {{"features", p.features},
                        {"dim", p.dim},
                        {"train_loss", p.train_loss},
                        {"val_mse_curve", p.val_mse},
                        {"train_mse", mse_json(p.train)},
                        {"val_mse", mse_json(p.val)},
                        {"val_r2", p.val_r2}};
    if (ev) q["eval_mse"] = mse_json(p.eval);
    j["probes"].push_back(q);
  }
  j["frozen"] = r.weights_digest_before == r.weights_digest_after;
  j["weights_digest_before"] = hex(r.weights_digest_before);
  j["weights_digest_after"] = hex(r.weights_digest_after);
  j["extract_s"] = r.extract_s;
  j["train_s"] = r.train_s;
  return j.dump(2);
}

std::string probe_table(const ProbeResult& r) {
  const bool ev = r.eval_samples > 0;
  std::string s = "| features (" + r.options.head + " probe, " + r.policy_method + " policy) | val MSE | position | "
                  "orientation | gripper | R^2 vs mean |" + std::string(ev ? " eval-data MSE |" : "") +
                  "\n| --- | --- | --- | --- | --- | --- |" + std::string(ev ? " --- |" : "") + "\n";
  char line[256];
  auto row = [&](const std::string& name, const ProbeMse& m, double r2, const ProbeMse& e) {
    std::snprintf(line, sizeof(line), "| %s | %.4f | %.4f | %.4f | %.4f | %.3f |", name.c_str(), m.all, m.position,
                  m.orientation, m.gripper, r2);
    s += line;
    if (ev) {
      std::snprintf(line, sizeof(line), " %.4f |", e.all);
      s += line;
    }
    s += "\n";
  };
  const double base = r.baseline_val.all;
  for (const auto& p : r.runs)
    row(p.features == "vision" ? "z_v (frozen vision chunk)" : "z_s (frozen proprio chunk)", p.val, p.val_r2, p.eval);
  row("mean of train targets", r.baseline_val, 0.0, r.baseline_eval);
  row("the policy itself", r.policy_val, base > 0 ? 1.0 - r.policy_val.all / base : 0.0, r.policy_eval);
  return s;
}

}  // namespace gap::inference
