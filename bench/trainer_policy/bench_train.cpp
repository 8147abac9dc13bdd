// gap-bench train: training throughput of the cpu-small and paper policies next to the
// equivalent PyTorch Python loop (reference_train.py: same model, batch, threads), as
// ratios measured in one run; and the time to train cpu-small GAP on 50 demonstrations.
// Prints one JSON object.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "gap/trainer_policy/train.hpp"
#include "synthetic.hpp"
#include "trainer_impl.hpp"

#include <torch/csrc/autograd/profiler_legacy.h>

using namespace gap::trainer_policy;
using nlohmann::json;

namespace {

// Process CPU time (all threads): on a shared, oversubscribed machine wall time mostly
// measures the neighbours, CPU time per sample much less so.
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// /proc/loadavg's first three fields: the neighbours' load during the run.
std::string loadavg() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return a + " " + b + " " + c;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Times PolicyTrainer::step (method gap, per-sample hook, concat fusion, 2 cameras) on a
// fixed random batch: the same work reference_train.py times.
json bench_cpp(const std::string& preset, int batch, int steps, int warmup, const std::string& profile = {}) {
  ModelConfig c = preset_config(preset);
  c.method = Method::kGap;
  c.fusion = Fusion::kConcat;
  c.cameras = {"front", "wrist"};
  c.horizon = 9;
  c.state_mean.assign(7, 0.f);
  c.state_std.assign(7, 1.f);
  c.action_mean.assign(8, 0.f);
  c.action_std.assign(8, 1.f);
  torch::manual_seed(0);
  PolicyTrainer tr(c, 3e-4, 0.0, GapOptions{}, torch::Device(torch::kCPU));
  const int64_t B = batch, H = 5, C = 2;
  TorchBatch b;
  b.size = B;
  b.images = torch::randint(0, 256, {B, H * C * c.image_height * c.image_width * 3}, torch::kUInt8);
  b.state = torch::randn({B, H, 7});
  b.action = torch::randn({B, 9, 8});
  b.rho = torch::rand({B});
  b.keep = torch::ones({B});
  b.global_rho_mean = b.rho.mean().item<double>();
  for (int i = 0; i < warmup; ++i) tr.step(b, true, nullptr);
  if (!profile.empty()) {
    // The autograd profiler's chrome trace of the timed steps (reference_train.py
    // --profile writes the same for Python); timing below is then not representative.
    torch::autograd::profiler::RecordProfile guard(profile);
    for (int i = 0; i < steps; ++i) tr.step(b, true, nullptr);
  }
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = cpu_seconds();
  for (int i = 0; i < steps; ++i) tr.step(b, true, nullptr);
  const double dt = seconds_since(t0);
  const double cpu = cpu_seconds() - c0;
  int64_t params = 0;
  for (const auto& p : tr.net()->parameters()) params += p.numel();
  return {{"preset", preset}, {"batch", batch}, {"steps", steps}, {"seconds", dt}, {"cpu_seconds", cpu},
          {"samples_per_s", static_cast<double>(B * steps) / dt},
          {"samples_per_cpu_s", static_cast<double>(B * steps) / cpu}, {"params", params}};
}

json bench_python(const std::string& python, const std::string& preset, int batch, int steps, int warmup,
                  int threads, const std::string& dense, const std::string& profile = {}) {
  const std::string script = std::string(GAP_SOURCE_DIR) + "/bench/trainer_policy/reference_train.py";
  const std::string cmd = python + " " + script + " --preset " + preset + " --batch " + std::to_string(batch) +
                          " --steps " + std::to_string(steps) + " --warmup " + std::to_string(warmup) +
                          " --threads " + std::to_string(threads) + " --dense " + dense +
                          (profile.empty() ? std::string() : " --profile " + profile) + " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> p(popen(cmd.c_str(), "r"), pclose);
  if (!p) return {{"error", "cannot run " + python}};
  std::string out;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, p.get())) out.append(buf, n);
  const auto brace = out.rfind('{');
  try {
    if (brace == std::string::npos) throw std::runtime_error("no JSON");
    return json::parse(out.substr(brace));
  } catch (const std::exception&) {
    return {{"error", out.substr(0, 2000)}};
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench train: policy training throughput vs PyTorch Python; time to train on 50 demos"};
  int threads = 2, batch_small = 64, batch_paper = 8, steps_small = 8, steps_paper = 2, warmup = 2;
  int repeats = 2;
  int demos = 50, demo_length = 80, demo_epochs = 2, demo_batch = 64, demo_full_epochs = 100;
  std::string python = "/usr/bin/python3", scratch = "/tmp/gap-bench-train";
  bool skip_python = false, skip_paper = false, skip_demo = false;
  std::string profile_dir, dense = "auto";
  std::vector<std::string> python_dense = {"blas"};
  app.add_option("--threads", threads, "intra-op threads for both")->capture_default_str();
  app.add_option("--batch-small", batch_small)->capture_default_str();
  app.add_option("--batch-paper", batch_paper)->capture_default_str();
  app.add_option("--steps-small", steps_small)->capture_default_str();
  app.add_option("--steps-paper", steps_paper)->capture_default_str();
  app.add_option("--warmup", warmup)->capture_default_str();
  app.add_option("--repeats", repeats, "alternating C++ / Python runs; best and median of each are reported")->capture_default_str();
  app.add_option("--python", python, "Python with Debian's python3-torch")->capture_default_str();
  app.add_option("--demos", demos)->capture_default_str();
  app.add_option("--demo-length", demo_length, "steps per demonstration")->capture_default_str();
  app.add_option("--demo-epochs", demo_epochs, "epochs actually run")->capture_default_str();
  app.add_option("--demo-batch", demo_batch)->capture_default_str();
  app.add_option("--demo-full-epochs", demo_full_epochs, "epochs the time is extrapolated to")->capture_default_str();
  app.add_option("--scratch", scratch, "directory for the synthetic dataset")->capture_default_str();
  app.add_flag("--skip-python", skip_python);
  app.add_flag("--skip-paper", skip_paper);
  app.add_flag("--skip-demo", skip_demo);
  app.add_option("--dense", dense, "C++ dense layers: auto (the trainer's default: blas with OpenBLAS, else onednn), "
                 "blas (torch::linear) or onednn (1x1 convolutions)")->check(CLI::IsMember({"auto", "onednn", "blas"}))->capture_default_str();
  app.add_option("--python-dense", python_dense,
                 "Python sides, each timed in the alternation: blas (stock nn.Linear / nn.TransformerEncoderLayer, "
                 "the reference) and/or onednn (reference_train.py --dense onednn: the C++ kernels)")
      ->check(CLI::IsMember({"onednn", "blas"}))->delimiter(',')->capture_default_str();
  app.add_option("--profile-dir", profile_dir,
                 "write autograd-profiler chrome traces of the first repeat's steps (SIDE-PRESET.trace, SIDE = cpp, "
                 "python, python_onednn; compare two with bench/trainer_policy/compare_profiles.py)");
  CLI11_PARSE(app, argc, argv);
  set_compute_threads(threads);
  json out;
  out["bench"] = "train";
  out["threads"] = threads;
  out["loadavg_start"] = loadavg();
  out["note"] =
      "samples/s of PolicyTrainer::step (method gap, concat, 2 cameras, H=5, L=9, Adam) vs the same step in PyTorch "
      "Python (bench/trainer_policy/reference_train.py), alternating repeats; cpp/python: best run of each side "
      "(samples_per_s_median: the median); ratio = C++ / stock Python (nn.Linear, nn.TransformerEncoderLayer) in "
      "wall time of the best runs, ratio_median of the medians, ratio_cpu_time in process CPU time; "
      "ratio_onednn* = C++ / Python with the C++ kernels (reference_train.py --dense onednn), when measured";
  out["mkldnn"] = at::hasMKLDNN() && at::globalContext().userEnabledMkldnn();
  json thr = json::array();
  struct P {
    std::string name;
    int batch, steps;
  };
  std::vector<P> presets = {{"cpu-small", batch_small, steps_small}};
  if (!skip_paper) presets.push_back({"paper", batch_paper, steps_paper});
  // Alternating repeats, best of each: on a shared machine a neighbour's burst hits one
  // side at random; the best run is the least disturbed one.
  auto best = [](const json& a, const json& b) {
    if (!a.contains("samples_per_s")) return b;
    if (!b.contains("samples_per_s")) return a;
    return a["samples_per_s"].get<double>() >= b["samples_per_s"].get<double>() ? a : b;
  };
  // One side of the comparison: C++ with the given dense kernels, or Python with them.
  struct Side {
    std::string name;  // key in the JSON
    bool cpp;
    std::string dense;
  };
  std::vector<Side> sides = {{"cpp", true, dense}};
  if (!skip_python)
    for (const auto& d : python_dense) sides.push_back({d == "blas" ? "python" : "python_" + d, false, d});
  auto median = [](std::vector<double> v) {
    if (v.empty()) return -1.0;
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  };
  for (const auto& p : presets) {
    json r;
    r["preset"] = p.name;
    r["repeats"] = repeats;
    std::map<std::string, std::vector<double>> sps, cps;
    for (int k = 0; k < repeats; ++k) {
      for (const auto& sd : sides) {
        const std::string prof = k == 0 && !profile_dir.empty() ? profile_dir + "/" + sd.name + "-" + p.name + ".trace" : "";
        json x;
        if (sd.cpp) {
          set_dense_kernel(sd.dense == "onednn" ? DenseKernel::kOneDnn
                           : sd.dense == "blas"  ? DenseKernel::kBlas
                                                 : DenseKernel::kAuto);
          x = bench_cpp(p.name, p.batch, p.steps, warmup, prof);
          set_dense_kernel(DenseKernel::kAuto);
        } else {
          x = bench_python(python, p.name, p.batch, p.steps, warmup, threads, sd.dense, prof);
        }
        x["dense"] = sd.dense;
        sps[sd.name].push_back(x.value("samples_per_s", -1.0));
        cps[sd.name].push_back(x.value("samples_per_cpu_s", -1.0));
        r[sd.name] = k == 0 ? x : best(r[sd.name], x);
      }
    }
    for (const auto& sd : sides) {
      r[sd.name + "_samples_per_s_runs"] = sps[sd.name];
      r[sd.name + "_samples_per_cpu_s_runs"] = cps[sd.name];
      r[sd.name]["samples_per_s_median"] = median(sps[sd.name]);
      r[sd.name]["samples_per_cpu_s_median"] = median(cps[sd.name]);
    }
    // ratio*: C++ over each Python side; best = best run of each, median = median of each.
    for (size_t i = 1; i < sides.size(); ++i) {
      const std::string& n = sides[i].name;
      if (!r[n].contains("samples_per_s")) continue;
      const std::string suf = n == "python" ? "" : n.substr(6);  // "", "_onednn"
      const json& c = r["cpp"];
      const json& q = r[n];
      r["ratio" + suf] = c["samples_per_s"].get<double>() / q["samples_per_s"].get<double>();
      r["ratio_median" + suf] = c["samples_per_s_median"].get<double>() / q["samples_per_s_median"].get<double>();
      r["ratio_cpu_time" + suf] = c["samples_per_cpu_s"].get<double>() / q["samples_per_cpu_s"].get<double>();
      r["ratio_cpu_time_median" + suf] =
          c["samples_per_cpu_s_median"].get<double>() / q["samples_per_cpu_s_median"].get<double>();
      r["same_param_count" + suf] = c["params"] == q["params"];
    }
    thr.push_back(r);
  }
  out["throughput"] = thr;
  if (!skip_demo) {
    namespace fs = std::filesystem;
    gap::trainer_policy::testing::SyntheticSpec spec;
    spec.episodes = demos;
    spec.length = demo_length;
    spec.size = 96;  // gap-train dataset's default resolution
    spec.cameras = 2;
    const auto t0 = std::chrono::steady_clock::now();
    const std::string data = gap::trainer_policy::testing::make_synthetic_dataset(scratch + "/data", spec);
    const double build_s = seconds_since(t0);
    TrainOptions o;
    o.data = data;
    o.out = scratch + "/policy.pt";
    fs::remove(o.out);
    o.model = preset_config("cpu-small");
    o.model.method = Method::kGap;
    o.epochs = demo_full_epochs;  // the schedule of a full run ...
    o.stop_after_epochs = demo_epochs;  // ... of which these epochs are run
    o.batch = demo_batch;
    o.threads = threads;
    o.progress = false;
    const auto t1 = std::chrono::steady_clock::now();
    const TrainSummary s = train_policy(o);
    const double train_s = seconds_since(t1);
    const double per_epoch = train_s / std::max(1, s.epochs_done);
    out["demo"] = {{"demos", demos},
                   {"steps_per_demo", demo_length},
                   {"samples", demos * demo_length},
                   {"image", "2 cameras 96x96 -> 32x32"},
                   {"batch", demo_batch},
                   {"epochs_run", s.epochs_done},
                   {"dataset_build_s", build_s},
                   {"train_s", train_s},
                   {"seconds_per_epoch", per_epoch},
                   {"samples_per_s", s.samples_per_s},
                   {"extrapolated_epochs", demo_full_epochs},
                   {"extrapolated_train_s", per_epoch * demo_full_epochs},
                   {"val_loss_last", s.records.empty() ? -1.0 : s.records.back().val_loss},
                   {"train_loss_last", s.records.empty() ? -1.0 : s.records.back().train_loss}};
  }
  out["loadavg_end"] = loadavg();
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}
