// A V4L2 device (UVC webcams, a RealSense's RGB node) through OpenCV's CAP_V4L2 backend.
// Properties go through VideoCapture::set, which OpenCV passes to V4L2 controls unscaled
// (docs/camera.md lists the v4l2-ctl names).
#include <gap/camera_status_t.hpp>

#include <opencv2/videoio.hpp>

#include <cmath>
#include <filesystem>

#include "gap/camera/camera_config.hpp"
#include "gap/common/log.hpp"
#include "source_impl.hpp"

namespace gap::camera {

namespace {

// V4L2's exposure_auto menu (linux/v4l2-controls.h): what CAP_PROP_AUTO_EXPOSURE takes on V4L2.
constexpr int kV4l2ExposureManual = 1;
constexpr int kV4l2ExposureAperturePriority = 3;

std::string fourcc_text(double v) {
  const auto c = static_cast<uint32_t>(v);
  std::string s;
  for (int i = 0; i < 4; ++i) {
    const char ch = static_cast<char>((c >> (8 * i)) & 0xff);
    s += (ch >= 32 && ch < 127) ? ch : '?';
  }
  return s;
}

class V4l2Source final : public FrameSource {
 public:
  V4l2Source(std::string device, const CameraConfig& config, Timebase& timebase)
      : device_(std::move(device)), description_("v4l2:" + device_), config_(config), timebase_(timebase),
        use_driver_stamp_(config.stamp == "driver") {}

  bool open(std::string* error) noexcept override {
    try {
      std::error_code ec;
      if (!std::filesystem::exists(device_, ec)) {
        *error = "no such device " + device_ + " (unplugged? `v4l2-ctl --list-devices`)";
        return false;
      }
      if (!cap_.open(device_, cv::CAP_V4L2)) {
        *error = "cannot open " + device_ + " as a V4L2 capture device (busy, or not a camera node)";
        return false;
      }
      configure();
      return true;
    } catch (const std::exception& e) {
      *error = device_ + ": " + e.what();
      cap_.release();
      return false;
    }
  }

  void close() noexcept override {
    try {
      cap_.release();
    } catch (...) {
    }
  }

  ReadStatus read(CapturedFrame* frame, std::string* error) noexcept override {
    try {
      if (!cap_.grab()) {
        *error = device_ + ": grab failed (unplugged, or no frame within capture.read_timeout_s)";
        return ReadStatus::kFailed;
      }
      const int64_t read_us = timebase_.now_us();
      if (!cap_.retrieve(image_) || image_.empty()) {
        *error = device_ + ": empty frame (a corrupt MJPG frame?)";
        return ReadStatus::kNoFrame;
      }
      frame->image = image_;
      // The V4L2 buffer timestamp: CLOCK_MONOTONIC for uvcvideo (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC,
      // taken at the frame's first USB packet). Plausible means not in the future and under 5 s old.
      const int64_t driver_us = std::llround(cap_.get(cv::CAP_PROP_POS_MSEC) * 1000.0);
      if (use_driver_stamp_ && driver_us > 0 && driver_us <= read_us + 1000 && read_us - driver_us < 5'000'000) {
        frame->capture_us = driver_us;
        frame->stamp_source = camera_status_t::STAMP_DRIVER;
      } else {
        if (use_driver_stamp_ && !warned_stamp_) {
          warned_stamp_ = true;
          gap::rt_log(gap::LogLevel::kWarn, "%s: the driver's buffer timestamp (%lld us) is not on CLOCK_MONOTONIC (now %lld us); "
                       "stamping with the read time",
                       device_.c_str(), static_cast<long long>(driver_us), static_cast<long long>(read_us));
        }
        frame->capture_us = read_us;
        frame->stamp_source = camera_status_t::STAMP_READ;
      }
      return ReadStatus::kFrame;
    } catch (const std::exception& e) {
      *error = device_ + ": " + e.what();
      return ReadStatus::kFailed;
    }
  }

  const std::string& description() const noexcept override { return description_; }

 private:
  void set(int prop, double value, const char* what) {
    if (!cap_.set(prop, value))
      GAP_LOG_WARN("%s: the device refused %s = %g (not supported?)", device_.c_str(), what, value);
  }

  void configure() {
    const CameraConfig& c = config_;
    if (c.pixel_format != "any") {
      const std::string& f = c.pixel_format;
      set(cv::CAP_PROP_FOURCC, cv::VideoWriter::fourcc(f[0], f[1], f[2], f[3]), "pixel format");
    }
    set(cv::CAP_PROP_FRAME_WIDTH, c.capture_width, "width");
    set(cv::CAP_PROP_FRAME_HEIGHT, c.capture_height, "height");
    set(cv::CAP_PROP_FPS, c.rate_hz, "frame rate");
    set(cv::CAP_PROP_BUFFERSIZE, c.buffers, "buffer count");
    // Exposure first: on many UVC cameras the absolute value is writable only in manual mode.
    set(cv::CAP_PROP_AUTO_EXPOSURE, c.auto_exposure ? kV4l2ExposureAperturePriority : kV4l2ExposureManual,
        "auto exposure (exposure_auto / auto_exposure)");
    if (!c.auto_exposure && c.exposure >= 0) set(cv::CAP_PROP_EXPOSURE, c.exposure, "exposure (exposure_time_absolute)");
    set(cv::CAP_PROP_AUTO_WB, c.auto_white_balance ? 1 : 0, "auto white balance (white_balance_automatic)");
    if (!c.auto_white_balance && c.white_balance_k >= 0)
      set(cv::CAP_PROP_WB_TEMPERATURE, c.white_balance_k, "white balance temperature");
    if (c.gain >= 0) set(cv::CAP_PROP_GAIN, c.gain, "gain");
    set(cv::CAP_PROP_AUTOFOCUS, c.auto_focus ? 1 : 0, "auto focus (focus_automatic_continuous)");
    if (!c.auto_focus && c.focus >= 0) set(cv::CAP_PROP_FOCUS, c.focus, "focus (focus_absolute)");

    const int w = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH));
    const int h = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT));
    const std::string fourcc = fourcc_text(cap_.get(cv::CAP_PROP_FOURCC));
    GAP_LOG_INFO("%s: %dx%d %s at %.1f Hz; exposure %g (auto %g), white balance %g K (auto %g), gain %g",
                 device_.c_str(), w, h, fourcc.c_str(), cap_.get(cv::CAP_PROP_FPS), cap_.get(cv::CAP_PROP_EXPOSURE),
                 cap_.get(cv::CAP_PROP_AUTO_EXPOSURE), cap_.get(cv::CAP_PROP_WB_TEMPERATURE),
                 cap_.get(cv::CAP_PROP_AUTO_WB), cap_.get(cv::CAP_PROP_GAIN));
    if (w != c.capture_width || h != c.capture_height)
      GAP_LOG_WARN("%s: asked for %dx%d, the device gives %dx%d (`v4l2-ctl -d %s --list-formats-ext`)",
                   device_.c_str(), c.capture_width, c.capture_height, w, h, device_.c_str());
    if (c.pixel_format != "any" && fourcc != c.pixel_format)
      GAP_LOG_WARN("%s: asked for %s, the device streams %s", device_.c_str(), c.pixel_format.c_str(), fourcc.c_str());
  }

  std::string device_;
  std::string description_;
  CameraConfig config_;
  Timebase& timebase_;
  bool use_driver_stamp_;
  bool warned_stamp_ = false;
  cv::VideoCapture cap_;
  cv::Mat image_;
};

}  // namespace

std::unique_ptr<FrameSource> make_v4l2_source(const std::string& device, const CameraConfig& config,
                                              Timebase& timebase) {
  return std::make_unique<V4l2Source>(device, config, timebase);
}

}  // namespace gap::camera
