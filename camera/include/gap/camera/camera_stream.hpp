#pragma once
/// @file camera_stream.hpp
/// One camera's loop: open the source (re-open with exponential backoff after a failure),
/// read a frame, crop / resize / convert it into the reused image_t, drop it if stale,
/// publish it, and send CAMERA_STATUS about once a second. After start-up a frame costs no
/// heap allocation (test_camera_alloc).

#include <gap/camera_status_t.hpp>
#include <gap/image_t.hpp>

#include <atomic>
#include <memory>
#include <string>

#include "gap/camera/camera_config.hpp"
#include "gap/camera/source.hpp"
#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/stats.hpp"

namespace gap::camera {

class AreaResizer;

/// Counters since start (the totals of camera_status_t).
struct StreamCounters {
  int64_t frames_captured = 0;
  int64_t published = 0;
  int64_t dropped_stale = 0;
  int64_t read_failures = 0;
  int64_t reopen_count = 0;
  int64_t open_failures = 0;
};

class CameraStream {
 public:
  /// Publishes image_t on camera_channel(config.name) and camera_status_t on CAMERA_STATUS.
  /// @param status_rate_hz 0: no status messages.
  CameraStream(gap::LcmNode& node, const CameraConfig& config, std::unique_ptr<FrameSource> source,
               Timebase& timebase, double status_rate_hz = 1.0);
  ~CameraStream();
  CameraStream(const CameraStream&) = delete;
  CameraStream& operator=(const CameraStream&) = delete;

  /// One unit of work: when closed, wait for the next open attempt (at most a short slice)
  /// and try it; when open, read one frame and publish it. Status when due. Never throws.
  void step() noexcept;
  /// step() until *stop is set.
  void run(const std::atomic<bool>& stop) noexcept;

  bool streaming() const noexcept { return state_ == camera_status_t::STATE_STREAMING; }
  const StreamCounters& counters() const noexcept { return counters_; }
  /// Current backoff before the next open attempt [us].
  int64_t backoff_us() const noexcept { return backoff_us_; }
  const std::string& last_error() const noexcept { return status_.last_error; }
  /// Capture -> publication age [us] of every frame published since start.
  const gap::DurationStats& total_ages() const noexcept { return total_age_us_; }
  /// The newest frame handed to LCM (valid after the first publication).
  const image_t& last_image() const noexcept { return image_; }
  /// Fill and return the status message as it would go out now.
  const camera_status_t& status_now() noexcept;

 private:
  void try_open(int64_t now) noexcept;
  void read_one() noexcept;
  void fail(const std::string& why, int64_t now) noexcept;
  bool convert(const cv::Mat& in) noexcept;
  void maybe_publish_status(int64_t now) noexcept;

  CameraConfig config_;
  std::unique_ptr<FrameSource> source_;
  Timebase& timebase_;
  gap::Publisher<image_t> image_pub_;
  gap::Publisher<camera_status_t> status_pub_;

  int8_t state_ = camera_status_t::STATE_OPENING;
  int64_t next_open_us_ = 0;
  int64_t backoff_us_ = 0;
  int consecutive_empty_ = 0;
  bool opened_before_ = false;
  bool frame_since_open_ = false;

  CapturedFrame frame_;
  image_t image_{};
  cv::Mat output_;     ///< a header over image_.data
  cv::Mat resized3_;   ///< scratch for a resized 3-channel frame
  cv::Mat resized1_;   ///< scratch for a resized mono frame
  std::unique_ptr<AreaResizer> resizer_;  ///< allocation-free area resize (src/area_resize.hpp)
  int64_t last_published_utime_ = 0;
  int8_t stamp_source_ = camera_status_t::STAMP_NONE;
  std::string error_;  ///< a source's message (reserved, so that reporting reuses it)

  StreamCounters counters_;
  camera_status_t status_{};
  int64_t status_period_us_ = 0;
  int64_t next_status_us_ = 0;
  int64_t window_start_us_ = 0;
  int64_t window_published_ = 0;
  gap::DurationStats age_us_;        ///< this status window
  gap::DurationStats total_age_us_;  ///< since start
};

/// gap-camera's body: the selected cameras, each in its own thread on CLOCK_MONOTONIC, until
/// SIGINT / SIGTERM or `duration_s` (0: no limit). Returns the exit code.
int run_cameras(const CameraProcessConfig& config, const gap::StandardOptions& options,
                const std::string& base_dir, double duration_s);

}  // namespace gap::camera
