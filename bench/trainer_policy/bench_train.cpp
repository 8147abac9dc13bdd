// gap-bench train: training speed of the cpu-small and paper policies next to stock PyTorch
// (reference_train.py: the same model with nn.Linear / nn.TransformerEncoderLayer, the same
// BLAS and threads), as ratios measured in one run with alternating repeats:
//   kernels: PolicyTrainer::step on one random batch in memory (kernels + per-step overhead),
//            C++ as it trains, C++ with ATen's kernels only (as Python), and Python;
//   epochs:  whole training epochs from a dataset on disk (gap-train-policy's train_policy
//            vs a DataLoader with worker processes): kernels + data pipeline + per-step overhead;
// for each thread count and preset; and the time to train cpu-small GAP on 50 demonstrations.
// Prints one JSON object (gap-bench adds the environment: load, CPU time, BLAS).
#include <fcntl.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/app.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/trainer_policy/train.hpp"
#include "synthetic.hpp"
#include "trainer_impl.hpp"
#include "fused_adam.hpp"

#include <torch/csrc/autograd/profiler_legacy.h>

using namespace gap::trainer_policy;
using nlohmann::json;

namespace {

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
  const double c0 = gap::process_cpu_seconds();
  for (int i = 0; i < steps; ++i) tr.step(b, true, nullptr);
  const double dt = seconds_since(t0);
  const double cpu = gap::process_cpu_seconds() - c0;
  int64_t params = 0;
  for (const auto& p : tr.net()->parameters()) params += p.numel();
  return {{"preset", preset}, {"batch", batch}, {"steps", steps}, {"seconds", dt}, {"cpu_seconds", cpu},
          {"samples_per_s", static_cast<double>(B * steps) / dt},
          {"samples_per_cpu_s", static_cast<double>(B * steps) / cpu}, {"params", params}};
}

// Runs `argv` (gap::spawn_child) with stdout and stderr into one pipe: its exit code and
// everything it wrote (a command that cannot start writes why and exits 127).
struct Captured {
  int rc = -1;
  std::string output;
};
Captured run_captured(const std::vector<std::string>& argv) {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) return {-1, "pipe failed"};
  gap::ChildSpec spec;
  spec.argv = argv;
  spec.output_fd = fds[1];
  Captured c;
  try {
    gap::ChildProcess child(spec);
    close(fds[1]);
    char buf[4096];
    for (ssize_t n; (n = read(fds[0], buf, sizeof buf)) != 0;) {
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) break;
      c.output.append(buf, static_cast<size_t>(n));
    }
    c.rc = child.wait();
  } catch (const std::exception& e) {
    close(fds[1]);
    c.output = e.what();
  }
  close(fds[0]);
  return c;
}

json run_python(const std::string& python, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {python, std::string(GAP_SOURCE_DIR) + "/bench/trainer_policy/reference_train.py"};
  argv.insert(argv.end(), args.begin(), args.end());
  const std::string out = run_captured(argv).output;
  // The result is the last line (one JSON object); anything before it is the script's log.
  const size_t end = out.find_last_not_of("\n");
  const size_t line = end == std::string::npos ? std::string::npos : out.rfind('\n', end);
  const std::string last = end == std::string::npos ? "" : out.substr(line == std::string::npos ? 0 : line + 1);
  try {
    json j = json::parse(last);
    if (!j.is_object()) throw std::runtime_error("not an object");
    return j;
  } catch (const std::exception&) {
    return {{"error", out.substr(0, 2000)}};
  }
}

json bench_python(const std::string& python, const std::string& preset, int batch, int steps, int warmup,
                  int threads, const std::string& dense, const std::string& profile = {}) {
  std::vector<std::string> args = {"--preset", preset, "--batch", std::to_string(batch), "--steps",
                                   std::to_string(steps), "--warmup", std::to_string(warmup), "--threads",
                                   std::to_string(threads), "--dense", dense};
  if (!profile.empty()) args.insert(args.end(), {"--profile", profile});
  return run_python(python, args);
}

// Whole epochs with gap-train-policy itself, a fresh process like the Python side's (in this
// process, after the other sections, the same epochs ran up to 8% slower): per epoch the
// training pass's wall and CPU time (loader threads included) from its JSONL.
json epochs_cpp(const std::string& data, const std::string& preset, int batch, int epochs, int threads,
                const std::string& scratch) {
  const std::string exe = (std::filesystem::canonical("/proc/self/exe").parent_path() / "gap-train-policy").string();
  const std::string ckpt = scratch + "/epochs-" + preset + ".pt";
  std::filesystem::remove(ckpt);
  const auto t0 = std::chrono::steady_clock::now();
  const Captured run = run_captured({exe, "--data", data, "--out", ckpt, "--preset", preset, "--method", "gap",
                                     "--fusion", "concat", "--batch", std::to_string(batch), "--epochs",
                                     std::to_string(epochs), "--threads", std::to_string(threads), "--no-progress"});
  json ep = json::array();
  std::ifstream f(ckpt + ".jsonl");
  for (std::string line; std::getline(f, line);) {
    const json r = json::parse(line, nullptr, false);
    if (!r.is_object() || r.value("type", "") == "header") continue;
    const double sec = r.value("seconds", 0.0), sps = r.value("samples_per_s", 0.0);
    ep.push_back({{"seconds", sec}, {"cpu_seconds", r.value("cpu_seconds", 0.0)}, {"samples", sps * sec},
                  {"samples_per_s", sps}, {"loss_last", r.value("train_loss", 0.0)}});
  }
  if (run.rc != 0 || ep.empty()) return {{"error", run.output.substr(0, 2000)}};
  return {{"epochs", ep}, {"run_s", seconds_since(t0)}};
}

json epochs_python(const std::string& python, const std::string& data, const std::string& preset, int batch,
                   int epochs, int threads, int workers, const std::string& resize, const std::string& scratch) {
  // A checkpoint per epoch like train_policy's (its page-cache writeback overlaps the next epoch on both sides).
  return run_python(python, {"--data", data, "--preset", preset, "--batch", std::to_string(batch), "--epochs",
                             std::to_string(epochs), "--threads", std::to_string(threads), "--workers",
                             std::to_string(workers), "--resize", resize, "--save",
                             scratch + "/epochs-" + preset + "-python.pt"});
}

// dense()'s two kernels, torch::linear (the BLAS) and the 1x1 oneDNN convolution, forward +
// backward at every dense shape of the preset's network (rows of a batch of `batch`): the
// measurement behind DenseKernel::kAuto. Best of 3 blocks of `iters` calls, microseconds.
json bench_dense_shapes(const std::string& preset, int batch, int iters) {
  const ModelConfig c = preset_config(preset);
  const int64_t B = batch, H = c.history, C = 2, L = 9, d = c.d_model;
  int64_t flat = 512;
  if (c.encoder == "convnet") {
    int64_t h = c.image_height, w = c.image_width;
    for (size_t i = 0; i < c.conv_channels.size(); ++i) h = (h + 1) / 2, w = (w + 1) / 2;
    flat = c.conv_channels.back() * h * w;
  }
  struct Shape {
    std::string where;
    int64_t rows, in, out;
  };
  const int64_t fr = B * H * C, pr = B * H;
  const std::vector<Shape> shapes = {
      {"encoder.out", fr, flat, c.feature_dim}, {"vproj", fr, c.feature_dim, d},
      {"vtrans.in_proj", fr, d, 3 * d},        {"vtrans.out_proj", fr, d, d},
      {"vtrans.linear1", fr, d, c.ff_dim},     {"vtrans.linear2", fr, c.ff_dim, d},
      {"pmlp.0", pr, 7, c.proprio_hidden},     {"pmlp.2", pr, c.proprio_hidden, c.proprio_hidden},
      {"pmlp.4", pr, c.proprio_hidden, d},     {"ptrans.in_proj", pr, d, 3 * d},
      {"ptrans.linear1", pr, d, c.ff_dim},     {"ptrans.linear2", pr, c.ff_dim, d},
      {"head.0", B, 2 * d, c.head_hidden},     {"head.2", B, c.head_hidden, c.head_hidden},
      {"head.4", B, c.head_hidden, L * 8}};
  json rows = json::array();
  int blas_wins = 0;
  for (const auto& sh : shapes) {
    torch::manual_seed(0);
    const torch::Tensor x = torch::randn({sh.rows, sh.in}).requires_grad_(true);
    const torch::Tensor w = torch::randn({sh.out, sh.in}).requires_grad_(true);
    const torch::Tensor b = torch::randn({sh.out}).requires_grad_(true);
    const torch::Tensor g = torch::randn({sh.rows, sh.out});
    auto time_us = [&](DenseKernel k) {
      set_dense_kernel(k);
      auto once = [&] { dense(x, w, b).backward(g); };
      for (int i = 0; i < 3; ++i) once();
      double best = 1e30;
      for (int blk = 0; blk < 3; ++blk) {
        const auto t0 = std::chrono::steady_clock::now();
        for (int i = 0; i < iters; ++i) once();
        best = std::min(best, seconds_since(t0) / iters * 1e6);
      }
      set_dense_kernel(DenseKernel::kAuto);
      return best;
    };
    const double tb = time_us(DenseKernel::kBlas), to = time_us(DenseKernel::kOneDnn);
    blas_wins += tb < to ? 1 : 0;
    rows.push_back({{"where", sh.where}, {"rows", sh.rows}, {"in", sh.in}, {"out", sh.out}, {"linear_us", tb},
                    {"onednn_conv_us", to}, {"linear_over_conv", tb / to}});
  }
  return {{"preset", preset}, {"batch", batch}, {"shapes", rows},
          {"linear_faster_at", blas_wins}, {"of", static_cast<int>(shapes.size())}};
}

double median_of(std::vector<double> v) {
  if (v.empty()) return -1.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// The steady epochs of one run (all but the first, which includes start-up, when there are
// two or more): mean wall and CPU seconds per epoch and samples per epoch.
struct EpochStats {
  double seconds = -1, cpu_seconds = -1, samples = 0;
};
EpochStats steady(const json& run) {
  EpochStats st;
  if (!run.contains("epochs") || run["epochs"].empty()) return st;
  const auto& e = run["epochs"];
  const size_t first = e.size() >= 2 ? 1 : 0;
  double w = 0, c = 0, n = 0;
  for (size_t i = first; i < e.size(); ++i) {
    w += e[i].value("seconds", 0.0);
    c += e[i].value("cpu_seconds", 0.0);
    n += e[i].value("samples", 0.0);
  }
  const double k = static_cast<double>(e.size() - first);
  st.seconds = w / k;
  st.cpu_seconds = c / k;
  st.samples = n / k;
  return st;
}

struct Options {
  std::vector<int> thread_counts = {1, 2};
  int batch_small = 64, batch_paper = 8, steps_small = 10, steps_paper = 2, warmup = 2;
  int repeats = 3, epochs = 2, workers = 2;
  int epoch_demos_small = 50, epoch_demos_paper = 2, epoch_length_small = 80, epoch_length_paper = 40;
  int demos = 50, demo_length = 80, demo_epochs = 2, demo_batch = 64, demo_full_epochs = 100;
  std::string python = "/usr/bin/python3", scratch = "/tmp/gap-bench-train";
  bool skip_python = false, skip_paper = false, skip_demo = false, skip_kernels = false, skip_epochs = false;
  bool skip_dense = false;
  int dense_iters = 20;
  std::string profile_dir, resize = "once";
};

void add_options(CLI::App& app, Options& o) {
  app.add_option("--threads", o.thread_counts, "intra-op thread counts, each measured for both sides")
      ->delimiter(',')->capture_default_str();
  app.add_option("--batch-small", o.batch_small)->capture_default_str();
  app.add_option("--batch-paper", o.batch_paper)->capture_default_str();
  app.add_option("--steps-small", o.steps_small, "kernels: timed steps per run")->capture_default_str();
  app.add_option("--steps-paper", o.steps_paper)->capture_default_str();
  app.add_option("--warmup", o.warmup)->capture_default_str();
  app.add_option("--repeats", o.repeats, "alternating runs of each side; best and median are reported")->capture_default_str();
  app.add_option("--epochs", o.epochs, "epochs per run (the first includes start-up; the rest are timed)")->capture_default_str();
  app.add_option("--workers", o.workers, "Python DataLoader worker processes")->capture_default_str();
  app.add_option("--resize", o.resize, "Python: resize frames once at start-up (as the C++ loader) or per_sample in "
                 "the workers")->check(CLI::IsMember({"once", "per_sample"}))->capture_default_str();
  app.add_option("--epoch-demos-small", o.epoch_demos_small, "episodes of the epoch dataset, cpu-small")->capture_default_str();
  app.add_option("--epoch-demos-paper", o.epoch_demos_paper, "episodes of the epoch dataset, paper")->capture_default_str();
  app.add_option("--epoch-length-small", o.epoch_length_small, "steps per episode, cpu-small")->capture_default_str();
  app.add_option("--epoch-length-paper", o.epoch_length_paper, "steps per episode, paper (one epoch of its train "
                 "split: 5 steps of 8 at the defaults, ~15 s at 1 thread)")->capture_default_str();
  app.add_option("--python", o.python, "Python with Debian's python3-torch")->capture_default_str();
  app.add_option("--demos", o.demos)->capture_default_str();
  app.add_option("--demo-length", o.demo_length, "steps per demonstration")->capture_default_str();
  app.add_option("--demo-epochs", o.demo_epochs, "epochs actually run")->capture_default_str();
  app.add_option("--demo-batch", o.demo_batch)->capture_default_str();
  app.add_option("--demo-full-epochs", o.demo_full_epochs, "epochs the time is extrapolated to")->capture_default_str();
  app.add_option("--scratch", o.scratch, "directory for the synthetic datasets")->capture_default_str();
  app.add_flag("--skip-python", o.skip_python);
  app.add_flag("--skip-paper", o.skip_paper);
  app.add_flag("--skip-demo", o.skip_demo);
  app.add_flag("--skip-kernels", o.skip_kernels);
  app.add_flag("--skip-epochs", o.skip_epochs);
  app.add_flag("--skip-dense", o.skip_dense, "skip the dense-kernel comparison per shape");
  app.add_option("--dense-iters", o.dense_iters, "dense: calls per timing block")->capture_default_str();
  app.add_option("--profile-dir", o.profile_dir,
                 "write autograd-profiler chrome traces of the first kernels repeat (SIDE-PRESET-tT.trace; compare two "
                 "with bench/trainer_policy/compare_profiles.py)");
}

// A preset as measured here: its batch and steps (kernels) and its epoch dataset's shape.
struct Preset {
  std::string name;
  int batch, steps, epoch_demos, epoch_length;
};

std::vector<Preset> presets_of(const Options& o) {
  std::vector<Preset> presets = {{"cpu-small", o.batch_small, o.steps_small, o.epoch_demos_small, o.epoch_length_small}};
  if (!o.skip_paper) presets.push_back({"paper", o.batch_paper, o.steps_paper, o.epoch_demos_paper, o.epoch_length_paper});
  return presets;
}

// One side's runs -> best / median summary; `speed` is samples per second.
struct Runs {
  std::vector<double> speed, cpu_speed;
  json best;
};

json summarize(const Runs& r) {
  json j = r.best;
  j["samples_per_s_runs"] = r.speed;
  j["samples_per_cpu_s_runs"] = r.cpu_speed;
  j["samples_per_s_best"] = r.speed.empty() ? -1.0 : *std::max_element(r.speed.begin(), r.speed.end());
  j["samples_per_s_median"] = median_of(r.speed);
  j["samples_per_cpu_s_best"] = r.cpu_speed.empty() ? -1.0 : *std::max_element(r.cpu_speed.begin(), r.cpu_speed.end());
  j["samples_per_cpu_s_median"] = median_of(r.cpu_speed);
  return j;
}

// a's speed over b's (best, median, per CPU-second) as "ratio<suffix>" ... into `into`.
void ratios(json& into, const std::string& suffix, const json& a, const json& b) {
  if (a.value("samples_per_s_best", -1.0) <= 0 || b.value("samples_per_s_best", -1.0) <= 0) return;
  into["ratio" + suffix] = a["samples_per_s_best"].get<double>() / b["samples_per_s_best"].get<double>();
  into["ratio_median" + suffix] = a["samples_per_s_median"].get<double>() / b["samples_per_s_median"].get<double>();
  into["ratio_cpu" + suffix] = a["samples_per_cpu_s_median"].get<double>() / b["samples_per_cpu_s_median"].get<double>();
}

const char* const kNote =
    "kernels: samples/s of one training step (method gap, concat, 2 cameras, H=5, L=9, Adam) on a random batch in "
    "memory; sides: cpp (as gap-train-policy trains: dense kernel by BLAS, small_bmm attention, adam_step), cpp_aten (ATen's "
    "kernels only: torch::linear, bmm, torch::optim::Adam, what Python runs), python (stock nn.Linear / nn.TransformerEncoderLayer). "
    "epochs: whole training epochs over the train split of a synthetic dataset on disk (96x96 frames, 2 cameras): "
    "cpp = gap-train-policy (mmap'd dataset, frames resized once, loader threads), python = DataLoader with worker "
    "processes; epoch_s = mean of a run's epochs after the first; best / median over the alternating repeats. "
    "ratio = cpp speed / python speed (best runs), ratio_median of the medians, ratio_cpu per CPU-second. "
    "dense: dense()'s kernels per shape of the network, forward + backward, best of 3 blocks.";

// "dense": dense()'s two kernels at every shape, per thread count and preset.
json dense_section(const Options& o, const std::vector<Preset>& presets) {
  json dn = json::array();
  for (int threads : o.thread_counts) {
    set_compute_threads(threads);
    for (const auto& p : presets) {
      json r = bench_dense_shapes(p.name, p.batch, p.name == "paper" ? o.dense_iters / 2 : o.dense_iters);
      r["threads"] = threads;
      dn.push_back(r);
    }
  }
  return dn;
}

// One kernels run of side `sd` (cpp, cpp_aten or python); the C++ kernel switches are put
// back to the defaults afterwards.
json kernels_run(const Options& o, const Preset& p, const std::string& sd, int threads, const std::string& prof) {
  if (sd == "python") return bench_python(o.python, p.name, p.batch, p.steps, o.warmup, threads, "blas", prof);
  set_dense_kernel(sd == "cpp" ? DenseKernel::kAuto : DenseKernel::kBlas);
  set_small_bmm(sd == "cpp");
  set_fused_adam(sd == "cpp");
  json x = bench_cpp(p.name, p.batch, p.steps, o.warmup, prof);
  set_dense_kernel(DenseKernel::kAuto);
  set_small_bmm(true);
  set_fused_adam(true);
  return x;
}

// "kernels": one training step on a batch in memory, the sides alternating, per thread
// count and preset.
json kernels_section(const Options& o, const std::vector<Preset>& presets) {
  json kern = json::array();
  for (int threads : o.thread_counts)
    for (const auto& p : presets) {
      set_compute_threads(threads);
      std::map<std::string, Runs> runs;
      const std::vector<std::string> sides = o.skip_python ? std::vector<std::string>{"cpp", "cpp_aten"}
                                                           : std::vector<std::string>{"cpp", "cpp_aten", "python"};
      for (int k = 0; k < o.repeats; ++k)
        for (const auto& sd : sides) {
          const std::string prof = k == 0 && !o.profile_dir.empty()
                                       ? o.profile_dir + "/" + sd + "-" + p.name + "-t" + std::to_string(threads) + ".trace"
                                       : "";
          const json x = kernels_run(o, p, sd, threads, prof);
          Runs& r = runs[sd];
          r.speed.push_back(x.value("samples_per_s", -1.0));
          r.cpu_speed.push_back(x.value("samples_per_cpu_s", -1.0));
          if (r.best.is_null() || x.value("samples_per_s", -1.0) >= r.best.value("samples_per_s", -1.0)) r.best = x;
        }
      json row{{"preset", p.name}, {"threads", threads}, {"batch", p.batch}, {"repeats", o.repeats}};
      for (const auto& sd : sides) row[sd] = summarize(runs[sd]);
      if (!o.skip_python) {
        ratios(row, "", row["cpp"], row["python"]);
        ratios(row, "_aten", row["cpp_aten"], row["python"]);
        row["same_param_count"] = row["cpp"]["params"] == row["python"]["params"];
      }
      kern.push_back(row);
    }
  return kern;
}

// One epochs run of side `sd` (cpp or python) added to `r`: its steady epochs' speed, and
// the run itself if it is the fastest so far.
void epochs_run(const Options& o, const Preset& p, const std::string& data, const std::string& sd, int threads,
                Runs& r) {
  const json x = sd == "cpp" ? epochs_cpp(data, p.name, p.batch, o.epochs, threads, o.scratch)
                             : epochs_python(o.python, data, p.name, p.batch, o.epochs, threads, o.workers, o.resize,
                                             o.scratch);
  const EpochStats st = steady(x);
  const double sp = st.seconds > 0 ? st.samples / st.seconds : -1.0;
  r.speed.push_back(sp);
  r.cpu_speed.push_back(st.cpu_seconds > 0 ? st.samples / st.cpu_seconds : -1.0);
  json y = x;
  y["epoch_s"] = st.seconds;
  y["epoch_cpu_s"] = st.cpu_seconds;
  y["samples_per_epoch"] = st.samples;
  if (r.best.is_null() || sp >= r.best.value("samples_per_s_of_run", -1.0)) {
    r.best = y;
    r.best["samples_per_s_of_run"] = sp;
  }
}

// "epochs": whole epochs from a synthetic dataset on disk, the sides alternating, per preset
// and thread count.
json epochs_section(const Options& o, const std::vector<Preset>& presets) {
  json eps = json::array();
  for (const auto& p : presets) {
    gap::trainer_policy::testing::SyntheticSpec spec;
    spec.episodes = p.epoch_demos;
    spec.length = p.epoch_length;
    spec.size = 96;  // gap-train dataset's default resolution
    spec.cameras = 2;
    const std::string data = gap::trainer_policy::testing::make_synthetic_dataset(o.scratch + "/epochs-" + p.name, spec);
    for (int threads : o.thread_counts) {
      std::map<std::string, Runs> runs;
      const std::vector<std::string> sides = o.skip_python ? std::vector<std::string>{"cpp"}
                                                           : std::vector<std::string>{"cpp", "python"};
      for (int k = 0; k < o.repeats; ++k)
        for (const auto& sd : sides) epochs_run(o, p, data, sd, threads, runs[sd]);
      json row{{"preset", p.name}, {"threads", threads}, {"batch", p.batch}, {"repeats", o.repeats},
               {"epochs_per_run", o.epochs}, {"episodes", p.epoch_demos}, {"episode_length", p.epoch_length}};
      if (!o.skip_python) row["python_workers"] = o.workers, row["python_resize"] = o.resize;
      for (const auto& sd : sides) row[sd] = summarize(runs[sd]);
      if (!o.skip_python) ratios(row, "", row["cpp"], row["python"]);
      eps.push_back(row);
    }
  }
  return eps;
}

// "demo": cpu-small GAP on `demos` demonstrations, a few epochs of a full run's schedule,
// extrapolated to the full run.
json demo_section(const Options& o) {
  const int threads = o.thread_counts.empty() ? 2 : o.thread_counts.back();
  gap::trainer_policy::testing::SyntheticSpec spec;
  spec.episodes = o.demos;
  spec.length = o.demo_length;
  spec.size = 96;  // gap-train dataset's default resolution
  spec.cameras = 2;
  const auto t0 = std::chrono::steady_clock::now();
  const std::string data = gap::trainer_policy::testing::make_synthetic_dataset(o.scratch + "/data", spec);
  const double build_s = seconds_since(t0);
  TrainOptions t;
  t.data = data;
  t.out = o.scratch + "/policy.pt";
  std::filesystem::remove(t.out);
  t.model = preset_config("cpu-small");
  t.model.method = Method::kGap;
  t.epochs = o.demo_full_epochs;  // the schedule of a full run ...
  t.stop_after_epochs = o.demo_epochs;  // ... of which these epochs are run
  t.batch = o.demo_batch;
  t.threads = threads;
  t.progress = false;
  const auto t1 = std::chrono::steady_clock::now();
  const TrainSummary s = train_policy(t);
  const double train_s = seconds_since(t1);
  const double per_epoch = train_s / std::max(1, s.epochs_done);
  return {{"demos", o.demos},
          {"steps_per_demo", o.demo_length},
          {"samples", o.demos * o.demo_length},
          {"image", "2 cameras 96x96 -> 32x32"},
          {"batch", o.demo_batch},
          {"threads", threads},
          {"epochs_run", s.epochs_done},
          {"dataset_build_s", build_s},
          {"train_s", train_s},
          {"seconds_per_epoch", per_epoch},
          {"samples_per_s", s.samples_per_s},
          {"extrapolated_epochs", o.demo_full_epochs},
          {"extrapolated_train_s", per_epoch * o.demo_full_epochs},
          {"val_loss_last", s.records.empty() ? -1.0 : s.records.back().val_loss},
          {"train_loss_last", s.records.empty() ? -1.0 : s.records.back().train_loss}};
}

// The load average is gap-bench's to record (its "environment": start, max, end).
int run_bench(const Options& o) {
  json out;
  out["bench"] = "train";
  out["blas"] = blas_library();
  out["dense_kernel"] = dense_kernel() == DenseKernel::kBlas ? "blas" : "onednn";
  out["mkldnn"] = at::hasMKLDNN() && at::globalContext().userEnabledMkldnn();
  out["note"] = kNote;
  const std::vector<Preset> presets = presets_of(o);
  if (!o.skip_dense) out["dense"] = dense_section(o, presets);
  if (!o.skip_kernels) out["kernels"] = kernels_section(o, presets);
  if (!o.skip_epochs) out["epochs"] = epochs_section(o, presets);
  if (!o.skip_demo) out["demo"] = demo_section(o);
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench train: policy training speed vs stock PyTorch (kernels and whole epochs); time to train on 50 demos",
               "gap-bench train"};
  Options o;
  add_options(app, o);
  return gap::run_main(app, argc, argv, [&] {
    if (!o.skip_python) gap::require_executable("--python", o.python);  // not after minutes of C++ runs
    return run_bench(o);
  });
}
