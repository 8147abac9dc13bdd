#include "gap/camera/camera_config.hpp"

#include <algorithm>
#include <set>
#include <stdexcept>

#include "gap/camera/source.hpp"
#include "gap/common/channels.hpp"

namespace gap::camera {

CameraProcessConfig::CameraProcessConfig() {
  wrist.name = "wrist";
  front.name = "front";
  front.source = "synthetic:checker";
}

std::vector<CameraConfig> CameraProcessConfig::selected() const {
  std::vector<CameraConfig> out;
  for (const auto& n : names) out.push_back(n == "front" ? front : wrist);
  return out;
}

const char* camera_channel(const std::string& name) noexcept {
  if (name == "wrist") return gap::channels::kCameraWrist;
  if (name == "front") return gap::channels::kCameraFront;
  return nullptr;
}

namespace {

void bind_one(ConfigSchema& s, const std::string& p, CameraConfig* c) {
  s.add(p + "source", &c->source, {},
        "v4l2:/dev/v4l/by-id/... (or a bare /dev/... path) | file:VIDEO_OR_IMAGE_FOLDER | synthetic:bars|checker");
  s.add(p + "capture.width", &c->capture_width, 16, 4096, "capture width asked of the device; synthetic: its size [px]");
  s.add(p + "capture.height", &c->capture_height, 16, 4096, "capture height [px]");
  s.add(p + "capture.rate_hz", &c->rate_hz, 1.0, 240.0, "frame rate asked of the device; file / synthetic: their pace");
  s.add(p + "capture.pixel_format", &c->pixel_format, {"MJPG", "YUYV", "any"},
        "V4L2 pixel format (any: the device's current one)");
  s.add(p + "capture.buffers", &c->buffers, 1, 10, "V4L2 driver buffers (few: a late read gets a recent frame)");
  s.add(p + "capture.read_timeout_s", &c->read_timeout_s, 1, 30,
        "V4L2: a grab gives up after this long (OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT, the smallest of the cameras)");
  s.add(p + "capture.file_max_mb", &c->file_max_mb, 1.0, 65536.0, "file source: decoded into memory up to this size [MB]");
  s.add(p + "controls.auto_exposure", &c->auto_exposure, "V4L2 auto exposure (false: fixed, the same in demos and deployment)");
  s.add(p + "controls.exposure", &c->exposure, -1, 1000000, "exposure_time_absolute [100 us]; -1: keep the device's");
  s.add(p + "controls.auto_white_balance", &c->auto_white_balance, "V4L2 auto white balance");
  s.add(p + "controls.white_balance_k", &c->white_balance_k, -1, 20000, "white_balance_temperature [K]; -1: keep");
  s.add(p + "controls.gain", &c->gain, -1, 100000, "gain; -1: keep");
  s.add(p + "controls.auto_focus", &c->auto_focus, "V4L2 continuous auto focus");
  s.add(p + "controls.focus", &c->focus, -1, 100000, "focus_absolute; -1: keep");
  s.add(p + "output.width", &c->width, 1, 4096, "published width [px] (what the policy was trained on)");
  s.add(p + "output.height", &c->height, 1, 4096, "published height [px]");
  s.add(p + "output.format", &c->format, {"rgb8", "bgr8", "mono8"}, "published pixel format (gap-sim: rgb8)");
  s.add(p + "output.crop", &c->crop, 0, 4, 0.0, 4096.0, "[x, y, w, h] in capture pixels; [] : see output.fit");
  s.add(p + "output.fit", &c->fit, {"crop", "stretch"},
        "without output.crop: crop = centre-crop to the output's aspect ratio, stretch = the whole frame");
  s.add(p + "timing.max_age_ms", &c->max_age_ms, 1.0, 10000.0,
        "a frame older than this when it would be published is dropped and counted (dropped_stale)");
  s.add(p + "timing.stamp", &c->stamp, {"driver", "read"},
        "driver: the V4L2 buffer timestamp (CLOCK_MONOTONIC); read: when the read returned");
  s.add(p + "timing.stamp_offset_ms", &c->stamp_offset_ms, 0.0, 1000.0,
        "subtracted from every stamp: the known delay from exposure to the stamp");
  s.add(p + "reopen.backoff_initial_ms", &c->backoff_initial_ms, 1.0, 60000.0, "first wait before re-opening a failed source");
  s.add(p + "reopen.backoff_max_ms", &c->backoff_max_ms, 1.0, 600000.0, "the wait doubles up to this");
  s.add(p + "reopen.max_read_failures", &c->max_read_failures, 1, 1000, "consecutive empty reads that count as a failure");
}

}  // namespace

void bind_camera_config(ConfigSchema& s, CameraProcessConfig* c) {
  s.add("camera.names", &c->names, "cameras this process runs: wrist -> CAMERA_WRIST, front -> CAMERA_FRONT");
  s.add("camera.status_rate_hz", &c->status_rate_hz, 0.1, 100.0, "CAMERA_STATUS per camera");
  s.add("camera.opencv_threads", &c->opencv_threads, 0, 64, "cv::setNumThreads (0: serial)");
  s.add("camera.realtime", &c->realtime, "SCHED_FIFO for the camera threads (--realtime)");
  s.add("camera.realtime_priority", &c->realtime_priority, 1, 99,
        "their SCHED_FIFO priority: below the arm driver's (80), so the bus cycle comes first");
  bind_one(s, "camera.wrist.", &c->wrist);
  bind_one(s, "camera.front.", &c->front);
}

void validate_camera_config(const CameraProcessConfig& config, const std::string& source_name) {
  if (config.names.empty()) throw ConfigError(source_name, "camera.names", "names no camera (wrist, front)");
  std::set<std::string> seen;
  for (const auto& n : config.names) {
    if (camera_channel(n) == nullptr)
      throw ConfigError(source_name, "camera.names", "unknown camera '" + n + "' (wrist, front)");
    if (!seen.insert(n).second) throw ConfigError(source_name, "camera.names", "camera '" + n + "' named twice");
  }
  for (const auto& c : config.selected()) {
    const std::string p = "camera." + c.name + ".";
    SourceSpec spec;
    try {
      spec = parse_source(c.source);
    } catch (const std::invalid_argument& e) {
      throw ConfigError(source_name, p + "source", e.what());
    }
    if (!c.crop.empty()) {
      if (c.crop.size() != 4) throw ConfigError(source_name, p + "output.crop", "needs [x, y, w, h] or []");
      if (c.crop[2] < 1 || c.crop[3] < 1) throw ConfigError(source_name, p + "output.crop", "width and height must be >= 1");
      // A file's size is known only when it is read; devices and patterns have the asked size.
      if (spec.kind != SourceKind::kFile &&
          (c.crop[0] + c.crop[2] > c.capture_width || c.crop[1] + c.crop[3] > c.capture_height))
        throw ConfigError(source_name, p + "output.crop",
                          "reaches outside the " + std::to_string(c.capture_width) + "x" +
                              std::to_string(c.capture_height) + " capture");
    }
    if (c.backoff_initial_ms > c.backoff_max_ms)
      throw ConfigError(source_name, p + "reopen.backoff_initial_ms", "is larger than reopen.backoff_max_ms");
  }
}

}  // namespace gap::camera
