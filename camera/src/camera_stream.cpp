#include "gap/camera/camera_stream.hpp"

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <thread>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/log.hpp"
#include "gap/common/realtime.hpp"
#include "area_resize.hpp"

namespace gap::camera {

namespace {

int channels_of(const std::string& format) { return format == "mono8" ? 1 : 3; }

int8_t image_format_of(const std::string& format) {
  if (format == "bgr8") return image_t::FORMAT_BGR8;
  if (format == "mono8") return image_t::FORMAT_MONO8;
  return image_t::FORMAT_RGB8;
}

constexpr int64_t kClosedSliceUs = 100'000;  // while waiting to re-open: how often stop and status are checked
constexpr size_t kErrorCapacity = 512;       // last_error is truncated to this, so reporting reuses its buffer

}  // namespace

CameraStream::CameraStream(gap::LcmNode& node, const CameraConfig& config, std::unique_ptr<FrameSource> source,
                           Timebase& timebase, double status_rate_hz)
    : config_(config),
      source_(std::move(source)),
      timebase_(timebase),
      image_pub_(node, camera_channel(config.name) != nullptr ? camera_channel(config.name) : config.name,
                 static_cast<size_t>(channels_of(config.format) * config.width * config.height) + 512),
      status_pub_(node, gap::channels::kCameraStatus, 2048) {
  const int ch = channels_of(config.format);
  image_.camera = config.name;
  image_.width = config.width;
  image_.height = config.height;
  image_.row_stride = ch * config.width;
  image_.pixel_format = image_format_of(config.format);
  image_.size = ch * config.width * config.height;
  image_.data.resize(static_cast<size_t>(image_.size));
  output_ = cv::Mat(config.height, config.width, CV_8UC(ch), image_.data.data());
  resized3_.create(config.height, config.width, CV_8UC3);
  resized1_.create(config.height, config.width, CV_8UC1);
  resizer_ = std::make_unique<AreaResizer>();
  error_.reserve(kErrorCapacity);

  status_.camera = config.name;
  status_.channel = image_pub_.channel();
  status_.source = source_->description();
  status_.state = camera_status_t::STATE_OPENING;
  status_.width = config.width;
  status_.height = config.height;
  status_.target_hz = config.rate_hz;
  status_.last_error.reserve(kErrorCapacity);
  backoff_us_ = std::llround(config.backoff_initial_ms * 1000.0);
  status_period_us_ = status_rate_hz > 0 ? std::llround(1e6 / status_rate_hz) : 0;
  window_start_us_ = timebase_.now_us();
  next_status_us_ = window_start_us_;
  next_open_us_ = window_start_us_;
}

CameraStream::~CameraStream() { source_->close(); }

void CameraStream::step() noexcept {
  const int64_t now = timebase_.now_us();
  if (state_ != camera_status_t::STATE_STREAMING) {
    if (now < next_open_us_) {
      timebase_.sleep_until_us(std::min(next_open_us_, now + kClosedSliceUs));
    } else {
      try_open(now);
    }
  } else {
    read_one();
  }
  maybe_publish_status(timebase_.now_us());
}

void CameraStream::run(const std::atomic<bool>& stop) noexcept {
  while (!stop.load(std::memory_order_relaxed)) step();
  source_->close();
}

void CameraStream::try_open(int64_t now) noexcept {
  error_.clear();
  if (source_->open(&error_)) {
    if (opened_before_) ++counters_.reopen_count;
    opened_before_ = true;
    frame_since_open_ = false;
    consecutive_empty_ = 0;
    state_ = camera_status_t::STATE_STREAMING;
    gap::rt_log(gap::LogLevel::kInfo, "camera %s: %s open", config_.name.c_str(), source_->description().c_str());
    return;
  }
  ++counters_.open_failures;
  fail(error_.empty() ? "open failed" : error_, now);
}

void CameraStream::fail(const std::string& why, int64_t now) noexcept {
  source_->close();
  state_ = camera_status_t::STATE_BACKOFF;
  next_open_us_ = now + backoff_us_;
  status_.last_error.assign(why, 0, kErrorCapacity - 1);
  status_.last_error_utime = now;
  // rt_log: never blocks the camera thread (which may run SCHED_FIFO) on stderr.
  gap::rt_log(gap::LogLevel::kWarn, "camera %s: %s; re-opening in %.0f ms", config_.name.c_str(), why.c_str(),
           static_cast<double>(backoff_us_) / 1000.0);
  backoff_us_ = std::min<int64_t>(2 * backoff_us_, std::llround(config_.backoff_max_ms * 1000.0));
}

void CameraStream::read_one() noexcept {
  error_.clear();
  const ReadStatus r = source_->read(&frame_, &error_);
  if (r == ReadStatus::kFailed) {
    fail(error_.empty() ? "read failed" : error_, timebase_.now_us());
    return;
  }
  if (r == ReadStatus::kNoFrame) {
    ++counters_.read_failures;
    if (++consecutive_empty_ >= config_.max_read_failures) {
      error_.insert(0, "no frame from the last reads: ");
      fail(error_, timebase_.now_us());
    }
    return;
  }
  ++counters_.frames_captured;
  consecutive_empty_ = 0;
  if (!frame_since_open_) {  // the source works again: the next failure starts from the first backoff
    frame_since_open_ = true;
    backoff_us_ = std::llround(config_.backoff_initial_ms * 1000.0);
  }
  const int64_t capture_us = frame_.capture_us - std::llround(config_.stamp_offset_ms * 1000.0);
  if (!convert(frame_.image)) {
    fail(error_, timebase_.now_us());
    return;
  }
  const int64_t age_us = timebase_.now_us() - capture_us;
  // Too old, or not newer than what already went out (stamps on a channel only increase).
  if (age_us > std::llround(config_.max_age_ms * 1000.0) || capture_us <= last_published_utime_) {
    ++counters_.dropped_stale;
    return;
  }
  image_.utime = capture_us;
  if (image_pub_.publish(&image_) < 0) {
    status_.last_error.assign("LCM publish failed");
    status_.last_error_utime = timebase_.now_us();
    return;
  }
  last_published_utime_ = capture_us;
  stamp_source_ = frame_.stamp_source;
  ++counters_.published;
  ++window_published_;
  age_us_.add(static_cast<double>(std::max<int64_t>(0, age_us)));
  total_age_us_.add(static_cast<double>(std::max<int64_t>(0, age_us)));
}

bool CameraStream::convert(const cv::Mat& in) noexcept {
  try {
    if (in.empty() || in.depth() != CV_8U || (in.channels() != 1 && in.channels() != 3)) {
      error_.assign("the source delivered a frame that is not 8-bit mono or BGR");
      return false;
    }
    const int W = config_.width, H = config_.height;
    cv::Rect rect(0, 0, in.cols, in.rows);
    if (!config_.crop.empty()) {
      rect = cv::Rect(static_cast<int>(config_.crop[0]), static_cast<int>(config_.crop[1]),
                      static_cast<int>(config_.crop[2]), static_cast<int>(config_.crop[3]));
      if (rect.x + rect.width > in.cols || rect.y + rect.height > in.rows) {
        error_.assign("output.crop reaches outside the ");
        error_.append(std::to_string(in.cols)).append("x").append(std::to_string(in.rows)).append(" frame");
        return false;
      }
    } else if (config_.fit == "crop") {
      // Centre-crop to the output's aspect ratio, so nothing is distorted.
      if (static_cast<int64_t>(in.cols) * H > static_cast<int64_t>(in.rows) * W) {
        rect.width = std::max(1, static_cast<int>(std::lround(static_cast<double>(in.rows) * W / H)));
        rect.x = (in.cols - rect.width) / 2;
      } else {
        rect.height = std::max(1, static_cast<int>(std::lround(static_cast<double>(in.cols) * H / W)));
        rect.y = (in.rows - rect.height) / 2;
      }
    }
    const cv::Mat roi(in, rect);
    const cv::Mat* src = &roi;
    if (rect.width != W || rect.height != H) {
      cv::Mat& dst = in.channels() == 3 ? resized3_ : resized1_;
      resizer_->resize(roi, dst);  // area average, allocation-free (cv::resize allocates per call)
      src = &dst;
    }
    const bool mono_in = src->channels() == 1;
    switch (image_.pixel_format) {
      case image_t::FORMAT_RGB8:
        cv::cvtColor(*src, output_, mono_in ? cv::COLOR_GRAY2RGB : cv::COLOR_BGR2RGB);
        break;
      case image_t::FORMAT_BGR8:
        if (mono_in) cv::cvtColor(*src, output_, cv::COLOR_GRAY2BGR); else src->copyTo(output_);
        break;
      default:
        if (mono_in) src->copyTo(output_); else cv::cvtColor(*src, output_, cv::COLOR_BGR2GRAY);
        break;
    }
    // cvtColor / copyTo keep a matching destination; a reallocation would leave image_.data behind.
    if (output_.data != image_.data.data()) {
      error_.assign("internal: the output buffer moved");
      return false;
    }
    return true;
  } catch (const std::exception& e) {
    error_.assign("conversion failed: ").append(e.what());
    return false;
  }
}

const camera_status_t& CameraStream::status_now() noexcept {
  const int64_t now = timebase_.now_us();
  status_.utime = now;
  status_.state = state_;
  status_.stamp_source = stamp_source_;
  const double window_s = static_cast<double>(now - window_start_us_) / 1e6;
  status_.rate_hz = window_s > 0 ? static_cast<double>(window_published_) / window_s : 0.0;
  status_.age_ms_mean = age_us_.mean() / 1000.0;
  status_.age_ms_p99 = age_us_.percentile(0.99) / 1000.0;
  status_.age_ms_max = age_us_.max() / 1000.0;
  status_.frames_captured = counters_.frames_captured;
  status_.published = counters_.published;
  status_.dropped_stale = counters_.dropped_stale;
  status_.read_failures = counters_.read_failures;
  status_.reopen_count = counters_.reopen_count;
  status_.open_failures = counters_.open_failures;
  return status_;
}

void CameraStream::maybe_publish_status(int64_t now) noexcept {
  if (status_period_us_ <= 0 || now < next_status_us_) return;
  status_now();
  status_pub_.publish(&status_);
  next_status_us_ = now + status_period_us_;
  window_start_us_ = now;
  window_published_ = 0;
  age_us_.reset();
}

int run_cameras(const CameraProcessConfig& config, const gap::StandardOptions& options, const std::string& base_dir,
                double duration_s) {
  cv::setNumThreads(config.opencv_threads);
  const auto cameras = config.selected();
  int timeout_s = 30;
  for (const auto& c : cameras) timeout_s = std::min(timeout_s, c.read_timeout_s);
  // OpenCV's V4L2 backend reads this when a device opens (default 10 s); the user's value wins.
  setenv("OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT", std::to_string(timeout_s).c_str(), 0);

  gap::LcmNode node(options.lcm_url);
  gap::rt_log_start();
  gap::install_stop_signal_handlers();
  MonotonicTimebase timebase;
  std::vector<std::unique_ptr<CameraStream>> streams;
  for (const auto& c : cameras) {
    streams.push_back(std::make_unique<CameraStream>(node, c, make_source(c, timebase, base_dir), timebase,
                                                     config.status_rate_hz));
    GAP_LOG_INFO("camera %s: %s -> %s %dx%d %s, %.1f Hz, stale after %.0f ms", c.name.c_str(), c.source.c_str(),
                 camera_channel(c.name), c.width, c.height, c.format.c_str(), c.rate_hz, c.max_age_ms);
  }
  std::atomic<bool> stop{false};
  std::vector<std::thread> threads;
  for (size_t i = 0; i < streams.size(); ++i) {
    threads.emplace_back([&config, &cameras, &streams, &stop, i] {
      if (config.realtime) {
        gap::RealtimeOptions ro;
        ro.enable = true;
        ro.priority = config.realtime_priority;
        ro.lock_memory = false;
        const gap::RealtimeResult r = gap::apply_realtime(ro);
        if (!r.all_ok(ro))
          GAP_LOG_WARN("camera %s: real-time set-up incomplete: %s", cameras[i].name.c_str(), r.message.c_str());
      }
      streams[i]->run(stop);
    });
  }
  const int64_t end_us = duration_s > 0 ? gap::monotonic_us() + std::llround(duration_s * 1e6) : 0;
  while (!gap::stop_requested() && (end_us == 0 || gap::monotonic_us() < end_us))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  stop = true;
  for (auto& t : threads) t.join();
  gap::rt_log_flush();
  for (size_t i = 0; i < streams.size(); ++i) {
    const StreamCounters& n = streams[i]->counters();
    GAP_LOG_INFO("camera %s: %lld captured, %lld published, %lld stale, %lld empty reads, %lld re-opens, %lld failed opens",
                 cameras[i].name.c_str(), static_cast<long long>(n.frames_captured), static_cast<long long>(n.published),
                 static_cast<long long>(n.dropped_stale), static_cast<long long>(n.read_failures),
                 static_cast<long long>(n.reopen_count), static_cast<long long>(n.open_failures));
  }
  return 0;
}

}  // namespace gap::camera
