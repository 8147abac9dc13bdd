// gap-bench camera: one CameraStream in real time (CLOCK_MONOTONIC, as gap-camera runs)
// on a file source (a generated MJPG video, decoded into memory at open) or a synthetic
// one, publishing over udpm to a subscriber in this process. One JSON object:
//  - published rate vs the target (stamps and wall clock), stale drops, read failures;
//  - frame age capture -> publication (the stream's own histogram, 1 ms buckets above
//    100 us, never optimistic) and capture -> receipt by an LCM subscriber (exact);
//  - CPU time of the camera thread per frame and of the whole process;
//  - heap allocations of the camera thread per frame after a warm-up second.
#include <time.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <thread>
#include <vector>

#include "alloc_counter.hpp"
#include "gap/camera/camera_stream.hpp"
#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/common/realtime.hpp"

using nlohmann::json;
namespace fs = std::filesystem;

namespace {

double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

/// A 3 s MJPG clip of a moving pattern, w x h at 30 fps.
std::string make_clip(const fs::path& dir, int w, int h) {
  fs::create_directories(dir);
  const std::string path = (dir / "bench_clip.avi").string();
  cv::VideoWriter out(path, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30.0, cv::Size(w, h));
  if (!out.isOpened()) throw std::runtime_error("cannot write " + path);
  for (int k = 0; k < 90; ++k) {
    cv::Mat f(h, w, CV_8UC3, cv::Scalar(40, 60, 80));
    cv::circle(f, cv::Point((k * 7) % w, h / 2), h / 6, cv::Scalar(30, 200, 240), -1);
    cv::rectangle(f, cv::Rect(w / 4, (k * 5) % h, w / 8, h / 8), cv::Scalar(200, 80, 20), -1);
    out.write(f);
  }
  return path;
}

struct Receiver {
  explicit Receiver(gap::LcmNode& n, const std::string& channel) : sub(n, channel, 10000) {}
  gap::QueuedSubscription<gap::image_t> sub;
  std::vector<double> age_ms;
  std::vector<int64_t> stamps;
};

/// The command line.
struct BenchOptions {
  double seconds = 10.0;
  double rate_hz = 30.0;
  std::string source;
  bool realtime = false;
  int capture_w = 640, capture_h = 480, out_w = 128, out_h = 128;

  void add(CLI::App& app) {
    app.add_option("--seconds", seconds, "measured run time (after a 1 s warm-up)")->capture_default_str();
    app.add_option("--rate", rate_hz, "target frame rate [Hz]")->capture_default_str();
    app.add_option("--source", source, "a gap-camera source (default: a generated 640x480 MJPG clip, file:)");
    app.add_flag("--realtime", realtime, "SCHED_FIFO (priority 40) for the camera thread, as gap-camera --realtime");
    app.add_option("--capture-width", capture_w)->capture_default_str();
    app.add_option("--capture-height", capture_h)->capture_default_str();
    app.add_option("--width", out_w, "output width")->capture_default_str();
    app.add_option("--height", out_h, "output height")->capture_default_str();
  }
};

/// SCHED_FIFO 40 for the calling thread, as gap-camera --realtime; what happened.
std::string make_realtime() {
  gap::RealtimeOptions ro;
  ro.enable = true;
  ro.priority = 40;
  ro.lock_memory = false;
  const gap::RealtimeResult r = gap::apply_realtime(ro);
  return r.all_ok(ro) ? "SCHED_FIFO 40" : "refused: " + r.message;
}

/// The camera thread's part: a 1 s warm-up, then `o.seconds` of stream.step() with `measuring`
/// set; rate, drops, CPU and allocations of that window.
json measure_stream(gap::camera::CameraStream& stream, const BenchOptions& o, std::atomic<bool>& measuring) {
  const int64_t warm_end = gap::monotonic_us() + 1'000'000;
  while (gap::monotonic_us() < warm_end) stream.step();  // opens, decodes the clip, first frames
  const gap::camera::StreamCounters before = stream.counters();
  measuring = true;
  const double cpu0 = thread_cpu_s();
  const int64_t t0 = gap::monotonic_us();
  const int64_t end = t0 + static_cast<int64_t>(o.seconds * 1e6);
  uint64_t allocations = 0;
  {
    gap::testing::AllocationCounter count;
    while (gap::monotonic_us() < end) stream.step();
    allocations = count.total();
  }
  const double wall = static_cast<double>(gap::monotonic_us() - t0) / 1e6;
  const double cpu = thread_cpu_s() - cpu0;
  measuring = false;
  const gap::camera::StreamCounters& n = stream.counters();
  const int64_t published = n.published - before.published;
  const double hz = static_cast<double>(published) / wall;
  const double frames = static_cast<double>(std::max<int64_t>(published, 1));
  return {{"published", published},
          {"published_hz", hz},
          {"rate_error_pct", 100.0 * (hz - o.rate_hz) / o.rate_hz},
          {"within_2pct", std::abs(hz - o.rate_hz) <= 0.02 * o.rate_hz},
          {"dropped_stale", n.dropped_stale - before.dropped_stale},
          {"read_failures", n.read_failures - before.read_failures},
          {"reopen_count", n.reopen_count},
          {"camera_thread_cpu_s", cpu},
          {"camera_cpu_ms_per_frame", published > 0 ? 1000.0 * cpu / frames : 0.0},
          {"camera_thread_cores_busy", cpu / wall},
          {"allocations", allocations},
          {"allocations_per_frame", published > 0 ? static_cast<double>(allocations) / frames : 0.0},
          {"measured_s", wall}};
}

/// Frame ages at publication (the stream's histogram) and at receipt (exact).
json age_json(const gap::DurationStats& ages, const Receiver& rx) {
  double stamp_hz = 0.0;
  if (rx.stamps.size() > 1)
    stamp_hz = static_cast<double>(rx.stamps.size() - 1) / (static_cast<double>(rx.stamps.back() - rx.stamps.front()) / 1e6);
  return {{"age_at_publish_ms",
           {{"note", "since start, incl. warm-up; DurationStats buckets (1 ms above 1 ms: upper edge)"},
            {"mean", ages.mean() / 1000.0},
            {"p50", ages.percentile(0.5) / 1000.0},
            {"p99", ages.percentile(0.99) / 1000.0},
            {"max", ages.max() / 1000.0}}},
          {"age_at_receipt_ms",
           {{"received", rx.age_ms.size()},
            {"stamp_hz", stamp_hz},
            {"p50", quantile(rx.age_ms, 0.5)},
            {"p99", quantile(rx.age_ms, 0.99)},
            {"max", quantile(rx.age_ms, 1.0)}}}};
}

/// One run: the stream publishing over udpm, a receiver thread in this process.
json run_bench(BenchOptions o) {
  const fs::path dir = fs::temp_directory_path() / ("gap_bench_camera_" + std::to_string(getpid()));
  if (o.source.empty()) o.source = "file:" + make_clip(dir, o.capture_w, o.capture_h);
  cv::setNumThreads(0);
  gap::camera::CameraConfig c;
  c.source = o.source;
  c.rate_hz = o.rate_hz;
  c.capture_width = o.capture_w;
  c.capture_height = o.capture_h;
  c.width = o.out_w;
  c.height = o.out_h;
  const std::string url = "udpm://239.255.76.67:" + std::to_string(21000 + getpid() % 20000) +
                          "?ttl=0&recv_buf_size=8388608";
  gap::LcmNode pub_node(url), sub_node(url);
  Receiver rx(sub_node, gap::camera::camera_channel(c.name));
  gap::camera::MonotonicTimebase timebase;
  gap::camera::CameraStream stream(pub_node, c, gap::camera::make_source(c, timebase), timebase, 1.0);

  std::atomic<bool> stop{false}, measuring{false};
  std::thread receiver([&] {
    while (!stop.load()) {
      sub_node.handle_for(50);
      const int64_t now = gap::monotonic_us();
      for (; !rx.sub.empty(); rx.sub.pop()) {
        const gap::image_t& f = rx.sub.front();
        if (!measuring.load()) continue;
        rx.age_ms.push_back(static_cast<double>(now - f.utime) / 1000.0);
        rx.stamps.push_back(f.utime);
      }
    }
  });
  const double cpu0_process = gap::process_cpu_seconds();
  json cam;
  std::string realtime_result = "off";
  std::thread camera([&] {
    if (o.realtime) realtime_result = make_realtime();
    cam = measure_stream(stream, o, measuring);
  });
  camera.join();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the last frames reach the receiver
  stop = true;
  receiver.join();

  json out = {{"benchmark", "camera"},
              {"source", o.source},
              {"capture", std::to_string(o.capture_w) + "x" + std::to_string(o.capture_h)},
              {"output", std::to_string(o.out_w) + "x" + std::to_string(o.out_h) + " rgb8"},
              {"target_hz", o.rate_hz},
              {"seconds", o.seconds},
              {"lcm_url", url},
              {"realtime", realtime_result},
              {"stream", cam}};
  out.update(age_json(stream.total_ages(), rx));
  out["process_cpu_s"] = gap::process_cpu_seconds() - cpu0_process;
  std::error_code ec;
  fs::remove_all(dir, ec);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench camera: gap-camera's stream at 30 Hz on a file source: rate, frame age, CPU, allocations",
               "gap-bench camera"};
  BenchOptions options;
  options.add(app);
  return gap::run_main(app, argc, argv, [&] {
    gap::set_log_level(gap::LogLevel::kWarn);
    // A file source that is not there is a typo (exit 2), not a camera to wait for.
    if (options.source.rfind("file:", 0) == 0 && !fs::exists(options.source.substr(5)))
      throw gap::ConfigError("--source", "source", "no such file or directory: " + options.source.substr(5));
    std::printf("%s\n", run_bench(options).dump(2).c_str());
    return 0;
  });
}
