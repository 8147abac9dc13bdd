// Linear probing of z_v (probe.hpp): frozen visual features of a checkpoint, ridge fits to the
// tool position, the task object's position and the expert phase, R^2 on the evaluation split.
#include "gap/trainer_policy/probe.hpp"

#include <gap/sim_task_t.hpp>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <map>
#include <stdexcept>
#include <utility>

#include "gap/common/channels.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "model.hpp"
#include "trainer_impl.hpp"

namespace gap::trainer_policy {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string read_string(torch::serialize::InputArchive& ar, const std::string& key) {
  c10::IValue v;
  ar.read(key, v);
  return v.toStringRef();
}

// Every `step`-th index so that at most `max` remain (0: all).
std::vector<int64_t> thin(std::vector<int64_t> idx, int64_t max) {
  if (max <= 0 || static_cast<int64_t>(idx.size()) <= max) return idx;
  std::vector<int64_t> out;
  const double step = static_cast<double>(idx.size()) / static_cast<double>(max);
  for (int64_t k = 0; k < max; ++k) out.push_back(idx[static_cast<size_t>(static_cast<double>(k) * step)]);
  return out;
}

// z_v [n][d] of the samples `idx`, in that order.
std::vector<float> features(PolicyNet& net, const ModelConfig& cfg, const trainer::Dataset& ds,
                            const std::vector<int64_t>& idx, int batch, int& dim) {
  LoaderSpec s;
  s.model = cfg;
  s.global_batch = std::max(1, batch);
  s.shuffle = false;
  s.drop_last = false;
  s.threads = 1;
  BatchLoader loader(ds, idx, s);
  loader.start_epoch(0);
  HostBatch hb;
  std::vector<float> out;
  torch::NoGradGuard ng;
  while (loader.next(hb)) {
    const TorchBatch tb = to_torch(hb, torch::Device(torch::kCPU));
    NetInputs in;
    in.images = tb.images;
    in.state = tb.state;
    const torch::Tensor z = net->forward(in).vision_features.contiguous().to(torch::kFloat32);
    dim = static_cast<int>(z.size(1));
    out.insert(out.end(), z.data_ptr<float>(), z.data_ptr<float>() + z.numel());
  }
  return out;
}

// SIM_TASK object 0 over one log: (utime, position), sorted by utime, and the object's name.
struct ObjectTrack {
  std::vector<std::pair<int64_t, std::array<double, 3>>> pos;
  std::string name;
};
ObjectTrack read_object_track(const std::string& path) {
  ObjectTrack t;
  trainer::LogReader r(path);
  trainer::LogEvent ev;
  gap::sim_task_t msg;
  while (r.next(&ev)) {
    if (ev.channel != gap::channels::kSimTask) continue;
    try {
      if (msg.decode(ev.data, 0, static_cast<int>(ev.size)) < 0 || msg.num_objects < 1) continue;
    } catch (const std::exception&) {
      continue;
    }
    t.pos.push_back({msg.utime, {msg.object_position[0][0], msg.object_position[0][1], msg.object_position[0][2]}});
    t.name = msg.object_name[0];
  }
  std::stable_sort(t.pos.begin(), t.pos.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  return t;
}

// One target: y for the fit and evaluation samples, k outputs.
struct Target {
  std::vector<double> fit, eval;
  int k = 0;
  std::vector<std::string> dims;
  std::string skipped;  // non-empty: why there is no value
};

json score(const Target& t, const std::vector<float>& xf, const std::vector<float>& xe, int64_t nf, int64_t ne, int d,
           double alpha) {
  if (!t.skipped.empty()) return {{"skipped", t.skipped}};
  const RidgeModel m = fit_ridge(xf, t.fit, nf, d, t.k, alpha);
  const std::vector<double> pe = ridge_predict(m, xe, ne), pf = ridge_predict(m, xf, nf);
  const std::vector<double> re = r_squared(t.eval, pe, ne, t.k), rf = r_squared(t.fit, pf, nf, t.k);
  auto mean = [](const std::vector<double>& v) {
    double s = 0;
    int n = 0;
    for (double x : v)
      if (std::isfinite(x)) {
        s += x;
        ++n;
      }
    return n ? s / n : std::nan("");
  };
  auto clean = [](const std::vector<double>& v) {
    json a = json::array();
    for (double x : v) a.push_back(std::isfinite(x) ? json(x) : json(nullptr));
    return a;
  };
  json j{{"dims", t.dims}, {"r2", clean(re)}, {"r2_mean", mean(re)}, {"fit_r2_mean", mean(rf)},
         {"samples", {{"fit", nf}, {"eval", ne}}}};
  if (t.dims.size() > 1 && t.dims[0].rfind("phase", 0) == 0) {
    // One-hot phase: the argmax of the regression as a classifier.
    auto accuracy = [&](const std::vector<double>& y, const std::vector<double>& p, int64_t n) {
      int64_t hit = 0;
      for (int64_t i = 0; i < n; ++i) {
        const auto row = [&](const std::vector<double>& v) { return v.begin() + i * t.k; };
        hit += std::max_element(row(y), row(y) + t.k) - row(y) == std::max_element(row(p), row(p) + t.k) - row(p);
      }
      return n ? static_cast<double>(hit) / static_cast<double>(n) : std::nan("");
    };
    j["accuracy"] = accuracy(t.eval, pe, ne);
    j["fit_accuracy"] = accuracy(t.fit, pf, nf);
    std::vector<int64_t> count(static_cast<size_t>(t.k), 0);
    for (int64_t i = 0; i < ne; ++i)
      ++count[static_cast<size_t>(std::max_element(t.eval.begin() + i * t.k, t.eval.begin() + (i + 1) * t.k) -
                                  (t.eval.begin() + i * t.k))];
    j["majority"] = ne ? static_cast<double>(*std::max_element(count.begin(), count.end())) / static_cast<double>(ne)
                       : std::nan("");
  }
  return j;
}

}  // namespace

std::string run_probe(const ProbeOptions& o) {
  if (o.threads > 0) set_compute_threads(o.threads);
  if (!fs::is_regular_file(o.policy)) throw std::runtime_error("cannot load policy " + o.policy + ": no such file");
  torch::serialize::InputArchive ar;
  try {
    ar.load_from(o.policy);
  } catch (const std::exception& e) {  // libtorch's message, without its stack trace
    const std::string what = e.what();
    throw std::runtime_error("cannot load policy " + o.policy + ": " + what.substr(0, what.find('\n')));
  }
  if (read_string(ar, "format") != "gap-policy") throw std::runtime_error(o.policy + ": not a gap-policy checkpoint");
  const ModelConfig cfg = model_config_from_json(read_string(ar, "config"));
  PolicyNet net(cfg);
  torch::serialize::InputArchive w;
  ar.read("model", w);
  net->load(w);
  net->eval();

  const trainer::Dataset ds = trainer::Dataset::open(o.data);
  check_dataset_matches(ds, cfg);
  const std::vector<int64_t> fit_idx = thin(split_indices(ds, o.fit_split), o.max_samples);
  const std::vector<int64_t> eval_idx = thin(split_indices(ds, o.eval_split), o.max_samples);
  if (fit_idx.empty() || eval_idx.empty())
    throw std::runtime_error(o.data + ": the probe needs samples in both splits '" + o.fit_split + "' (" +
                             std::to_string(fit_idx.size()) + ") and '" + o.eval_split + "' (" +
                             std::to_string(eval_idx.size()) + ")");
  int d = 0;
  const std::vector<float> xf = features(net, cfg, ds, fit_idx, o.batch, d);
  const std::vector<float> xe = features(net, cfg, ds, eval_idx, o.batch, d);
  const auto nf = static_cast<int64_t>(fit_idx.size()), ne = static_cast<int64_t>(eval_idx.size());

  // Episode of every sample (its row of the manifest).
  std::vector<size_t> episode_of(static_cast<size_t>(ds.num_samples()), 0);
  for (size_t e = 0; e < ds.episodes().size(); ++e)
    for (int64_t i = 0; i < ds.episodes()[e].length; ++i)
      episode_of[static_cast<size_t>(ds.episodes()[e].start + i)] = e;

  std::map<std::string, Target> targets;
  {
    Target& t = targets["tool_position"];
    t.k = 3;
    t.dims = {"x", "y", "z"};
    for (const auto* idx : {&fit_idx, &eval_idx})
      for (const int64_t i : *idx)
        for (int c = 0; c < 3; ++c) (idx == &fit_idx ? t.fit : t.eval).push_back(ds.state()[i * 7 + c]);
  }
  {
    Target& t = targets["object_position"];
    t.k = 3;
    t.dims = {"x", "y", "z"};
    std::map<std::string, ObjectTrack> tracks;  // by source log
    std::string name;
    for (const auto* idx : {&fit_idx, &eval_idx}) {
      for (const int64_t i : *idx) {
        if (!t.skipped.empty()) break;
        const auto& ep = ds.episodes()[episode_of[static_cast<size_t>(i)]];
        auto it = tracks.find(ep.source);
        if (it == tracks.end()) {
          std::string path = ep.source;
          if (!o.logs_dir.empty() && !fs::exists(path)) path = (fs::path(o.logs_dir) / fs::path(ep.source).filename()).string();
          if (ep.source.empty() || !fs::exists(path)) {
            t.skipped = "source log '" + ep.source + "' not found (--logs-dir DIR)";
            break;
          }
          it = tracks.emplace(ep.source, read_object_track(path)).first;
          if (it->second.pos.empty()) {
            t.skipped = "no SIM_TASK with objects in " + path + " (not a simulation log)";
            break;
          }
          name = it->second.name;
        }
        const auto& pos = it->second.pos;
        const int64_t u = ds.utime()[i];
        auto at = std::upper_bound(pos.begin(), pos.end(), u, [](int64_t v, const auto& p) { return v < p.first; });
        if (at != pos.begin()) --at;
        for (int c = 0; c < 3; ++c) (idx == &fit_idx ? t.fit : t.eval).push_back(at->second[static_cast<size_t>(c)]);
      }
    }
    if (t.skipped.empty()) t.dims = {name + ".x", name + ".y", name + ".z"};
  }
  {
    Target& t = targets["phase"];
    int classes = 0;
    for (const auto* idx : {&fit_idx, &eval_idx})
      for (const int64_t i : *idx) classes = std::max(classes, ds.expert_phase()[i] + 1);
    if (classes < 2) {
      t.skipped = "fewer than two expert phases in the dataset (expert_phase.i32)";
    } else {
      // Samples with an unknown phase (-1) count as none of the classes (an all-zero row).
      t.k = classes;
      for (int c = 0; c < classes; ++c) t.dims.push_back("phase" + std::to_string(c));
      for (const auto* idx : {&fit_idx, &eval_idx})
        for (const int64_t i : *idx)
          for (int c = 0; c < classes; ++c) (idx == &fit_idx ? t.fit : t.eval).push_back(ds.expert_phase()[i] == c ? 1.0 : 0.0);
    }
  }

  json out{{"policy", o.policy},
           {"data", o.data},
           {"method", to_string(cfg.method)},
           {"fusion", to_string(cfg.fusion)},
           {"features", d},
           {"ridge", o.ridge},
           {"fit_split", o.fit_split},
           {"eval_split", o.eval_split},
           {"samples", {{"fit", nf}, {"eval", ne}}}};
  for (const auto& [name, t] : targets) out["targets"][name] = score(t, xf, xe, nf, ne, d, o.ridge);
  return out.dump();
}

}  // namespace gap::trainer_policy
