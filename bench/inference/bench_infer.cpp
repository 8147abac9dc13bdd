// gap-bench infer: latency of one policy tick (observation in -> chunk out) for the
// cpu-small and paper presets, through InferNode in synchronous mode over memq:// (decode,
// image conversion, the network, encode and publish), with the frame cache on and off side
// by side: two nodes fed the same stream, in alternating blocks, so that both see the same
// machine load. Prints one JSON object.
#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/image_t.hpp>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gap/common/app.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/infer_node.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"

using namespace gap::inference;

namespace {

/// Process CPU time (all threads, user + system) [ms].
double cpu_ms() { return gap::process_cpu_seconds() * 1e3; }

/// One InferNode on its own memq:// bus, cache on or off, with its tick stream.
class Side {
 public:
  Side(const std::string& ckpt, int threads, bool cache) : node_("memq://") {
    auto backends = load_checkpoint(ckpt, "cpu", threads);
    InferConfig cfg;
    cfg.synchronous = true;
    cfg.threads = threads;
    cfg.frame_cache = cache;
    cfg.max_state_gap_ms = 1000;  // one ARM_STATE per tick here, not 1 kHz
    cams_ = backends.policy->cameras();
    H_ = backends.policy->history();
    infer_ = std::make_unique<InferNode>(node_, std::move(backends.policy), nullptr, cfg);
    states_ = std::make_unique<gap::Publisher<gap::arm_state_t>>(node_, gap::channels::kArmState);
    chunks_ = std::make_unique<gap::QueuedSubscription<gap::action_chunk_t>>(node_, gap::channels::kPolicyAction, 100000);
    for (const auto& c : cams_)
      pubs_.push_back(std::make_unique<gap::Publisher<gap::image_t>>(node_, camera_channel(c.name)));
    s_.num_joints = 6;
    s_.q.assign(6, 0);
    s_.dq.assign(6, 0);
    s_.tau.assign(6, 0);
    s_.ee_orientation[1] = 1;
    s_.gripper = 1;
    img_.width = img_.height = 128;
    img_.row_stride = 128 * 3;
    img_.pixel_format = gap::image_t::FORMAT_RGB8;
    img_.size = 128 * 128 * 3;
    img_.data.resize(static_cast<size_t>(img_.size));
  }

  /// Runs the next `n` ticks of the stream; ticks after the first H are measured.
  void run(int n) {
    for (int i = 0; i < n; ++i, ++k_) {
      const int64_t t = k_ * 100000;
      for (size_t c = 0; c < pubs_.size(); ++c) {
        // Frames that change every tick (a moving pattern), different per camera.
        for (size_t b = 0; b < img_.data.size(); ++b) img_.data[b] = static_cast<uint8_t>((b * (c + 3) + static_cast<size_t>(k_) * 7) & 0xff);
        img_.utime = t;
        pubs_[c]->publish(&img_);
      }
      node_.handle_pending();
      s_.utime = t;
      s_.ee_position[0] = 0.3 + 0.001 * static_cast<double>(k_ % 50);
      s_.ee_position[2] = 0.35;
      states_->publish(&s_);
      const BackendStats b0 = infer_->policy().stats();
      const double c0 = cpu_ms();
      const int64_t t0 = gap::monotonic_us();
      node_.handle_pending();  // the tick: observation -> policy -> chunk published
      const int64_t t1 = gap::monotonic_us();
      const double c1 = cpu_ms();
      const BackendStats b1 = infer_->policy().stats();
      if (k_ >= H_) {
        wall_.push_back(static_cast<double>(t1 - t0) / 1000.0);
        cpu_.push_back(c1 - c0);
        calls_ += b1.encoder_calls - b0.encoder_calls;
        encoded_ += b1.frames_encoded - b0.frames_encoded;
        reused_ += b1.frames_reused - b0.frames_reused;
      }
      gap::action_chunk_t c{};
      while (chunks_->pop_into(&c)) chunks.push_back(c);
    }
  }

  nlohmann::json summary() const {
    std::vector<double> w = wall_, c = cpu_;
    std::sort(w.begin(), w.end());
    std::sort(c.begin(), c.end());
    const auto pct = [](const std::vector<double>& v, double q) {
      return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
    };
    const auto mean = [](const std::vector<double>& v) {
      double s = 0;
      for (double x : v) s += x;
      return s / static_cast<double>(v.size());
    };
    const double n = static_cast<double>(w.size());
    return {{"ticks", w.size()},
            {"published", infer_->status().published},
            {"latency_ms_p50", pct(w, 0.5)},
            {"latency_ms_p99", pct(w, 0.99)},
            {"latency_ms_mean", mean(w)},
            {"latency_ms_max", w.back()},
            {"cpu_ms_per_tick_mean", mean(c)},
            {"cpu_ms_per_tick_p50", pct(c, 0.5)},
            {"cpu_per_wall", mean(c) / mean(w)},  // the cores a tick used: ~1 with 2 threads = one core was free
            {"encoder_calls_per_tick", static_cast<double>(calls_) / n},
            {"frames_encoded_per_tick", static_cast<double>(encoded_) / n},
            {"frames_reused_per_tick", static_cast<double>(reused_) / n},
            {"cached_frames", infer_->policy().stats().cached_frames}};
  }

  /// Ticks still to run for `measured` measured ticks.
  int remaining(int measured) const { return std::max<int>(0, H_ + measured - static_cast<int>(k_)); }
  std::vector<gap::action_chunk_t> chunks;

 private:
  gap::LcmNode node_;
  std::vector<CameraInput> cams_;
  int H_ = 0;
  std::unique_ptr<InferNode> infer_;
  std::unique_ptr<gap::Publisher<gap::arm_state_t>> states_;
  std::unique_ptr<gap::QueuedSubscription<gap::action_chunk_t>> chunks_;
  std::vector<std::unique_ptr<gap::Publisher<gap::image_t>>> pubs_;
  gap::arm_state_t s_{};
  gap::image_t img_{};
  int64_t k_ = 0;
  std::vector<double> wall_, cpu_;
  int64_t calls_ = 0, encoded_ = 0, reused_ = 0;
};

bool same_chunks(const std::vector<gap::action_chunk_t>& a, const std::vector<gap::action_chunk_t>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].obs_utime != b[i].obs_utime || a[i].position != b[i].position || a[i].orientation != b[i].orientation ||
        a[i].gripper != b[i].gripper)
      return false;
  return true;
}

nlohmann::json measure(const std::string& ckpt, int threads, int ticks, int rounds) {
  Side on(ckpt, threads, true), off(ckpt, threads, false);
  const int block = std::max(1, ticks / rounds);
  // Blocks in ABBA order, so that neither side always runs first after the other, until
  // both measured `ticks` (the first H ticks of each fill the history and are not measured).
  for (int r = 0; on.remaining(ticks) > 0 || off.remaining(ticks) > 0; ++r) {
    Side& first = r % 2 == 0 ? on : off;
    Side& second = r % 2 == 0 ? off : on;
    first.run(std::min(block, first.remaining(ticks)));
    second.run(std::min(block, second.remaining(ticks)));
  }
  if (on.chunks.empty()) throw std::runtime_error("ticks without a chunk");
  nlohmann::json out{{"checkpoint", ckpt}, {"cache_on", on.summary()}, {"cache_off", off.summary()}};
  out["chunks_identical"] = same_chunks(on.chunks, off.chunks);
  out["chunks_compared"] = std::min(on.chunks.size(), off.chunks.size());
  out["p50_speedup"] = out["cache_off"]["latency_ms_p50"].get<double>() / out["cache_on"]["latency_ms_p50"].get<double>();
  return out;
}

struct Options {
  std::string small, paper, work = "/tmp/gap-bench-infer";
  int threads = 2, ticks = 200, paper_ticks = 40, rounds = 4;
};

// Latency does not depend on training: synthetic checkpoints are built once (in --work) and
// reused; --cpu-small / --paper name real ones instead.
void find_or_make_checkpoints(Options& o) {
  if (!o.small.empty()) gap::require_file("--cpu-small", o.small);  // a typo: exit 2 before any work
  if (!o.paper.empty()) gap::require_file("--paper", o.paper);
  SyntheticCheckpointOptions so;
  so.threads = o.threads;
  if (o.small.empty() && std::filesystem::exists(o.work + "/cpu-small.ckpt")) o.small = o.work + "/cpu-small.ckpt";
  if (o.paper.empty() && std::filesystem::exists(o.work + "/paper.ckpt")) o.paper = o.work + "/paper.ckpt";
  if (o.small.empty()) {
    so.preset = "cpu-small";
    o.small = make_synthetic_checkpoint(o.work, so);
  }
  if (o.paper.empty()) {
    so.preset = "paper";
    so.batch = 2;
    so.max_steps_per_epoch = 1;
    so.episodes = 2;
    so.steps_per_episode = 12;
    o.paper = make_synthetic_checkpoint(o.work, so);
  }
}

// Too high: the 1-minute load average above the cores, or the neighbours' load at the start
// plus the cores this run kept busy above them (+0.5 for the average's noise: the rule of
// gap-bench's "environment" section). A load of 1.7 on 2 cores already left one core to
// this run (CPU time = wall time with 2 threads), which the first rule alone misses.
void judge_load(const std::array<double, 3>& load_start, double own_busy, long cores, nlohmann::json& out) {
  const auto load_end = gap::load_average();
  out["loadavg_end"] = load_end;
  out["cores_busy_here"] = own_busy;
  const double demand = std::max(load_start[0] + own_busy, load_end[0]);
  out["cpu_demand"] = demand;
  const bool too_high = std::max(load_start[0], load_end[0]) > static_cast<double>(cores) ||
                        demand > static_cast<double>(cores) + 0.5;
  out["load_too_high"] = too_high;
  if (too_high)
    out["note"] = "load too high: the 1-minute load average, or the load at the start plus this run's busy cores, "
                  "exceeded the cores; other processes competed for the CPU, so these latencies are not to be "
                  "compared with the quiet-machine targets";
}

int run_bench(Options o) {
  const auto load_start = gap::load_average();
  find_or_make_checkpoints(o);
  nlohmann::json out;
  out["benchmark"] = "infer";
  out["threads"] = o.threads;
  const long cores = sysconf(_SC_NPROCESSORS_ONLN);
  out["cores"] = cores;
  out["loadavg_start"] = load_start;
  const double cpu0 = cpu_ms();
  const int64_t wall0 = gap::monotonic_us();
  out["cpu_small"] = measure(o.small, o.threads, o.ticks, o.rounds);
  out["paper"] = measure(o.paper, o.threads, o.paper_ticks, o.rounds);
  const double own_busy = (cpu_ms() - cpu0) / (static_cast<double>(gap::monotonic_us() - wall0) / 1000.0);
  judge_load(load_start, own_busy, cores, out);
  out["target_paper_p50_ms"] = 30.0;
  out["target_cpu_small_p99_ms"] = 10.0;
  out["paper_within_target"] = out["paper"]["cache_on"]["latency_ms_p50"].get<double>() <= 30.0;
  out["cpu_small_within_target"] = out["cpu_small"]["cache_on"]["latency_ms_p99"].get<double>() <= 10.0;
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench infer: policy tick latency of the cpu-small and paper presets, frame cache on and off\n"
               "(JSON on stdout)", "gap-bench infer"};
  Options o;
  app.add_option("--cpu-small", o.small, "cpu-small checkpoint (default: build a synthetic one)");
  app.add_option("--paper", o.paper, "paper checkpoint (default: build a synthetic one)");
  app.add_option("--threads", o.threads, "intra-op threads")->capture_default_str();
  app.add_option("--ticks", o.ticks, "measured cpu-small ticks per cache setting")->capture_default_str();
  app.add_option("--paper-ticks", o.paper_ticks, "measured paper ticks per cache setting")->capture_default_str();
  app.add_option("--rounds", o.rounds, "alternating blocks per cache setting")->capture_default_str()->check(CLI::Range(1, 1000));
  app.add_option("--work", o.work, "scratch directory")->capture_default_str();
  return gap::run_main(app, argc, argv, [&] { return run_bench(o); });
}
