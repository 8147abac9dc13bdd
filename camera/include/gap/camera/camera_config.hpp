#pragma once
/// @file camera_config.hpp
/// gap-camera's configuration (config/camera.toml, docs/camera.md): the process's keys
/// (`camera.*`) and one section per camera (`camera.wrist.*`, `camera.front.*`); the
/// cameras in `camera.names` run, each in its own thread, publishing on its channel.

#include <string>
#include <vector>

#include "gap/common/config.hpp"

namespace gap::camera {

/// One camera: its source, capture settings, fixed controls, output and timing.
struct CameraConfig {
  std::string name = "wrist";  ///< "wrist" -> CAMERA_WRIST, "front" -> CAMERA_FRONT
  std::string source = "synthetic:bars";

  // capture: what is asked of the device (file / synthetic: what they produce)
  int capture_width = 640;
  int capture_height = 480;
  double rate_hz = 30.0;
  std::string pixel_format = "MJPG";  ///< MJPG | YUYV | any (the device's default)
  int buffers = 2;                    ///< V4L2 driver buffers: few, so a late read is not an old frame
  int read_timeout_s = 1;             ///< V4L2: a grab waits at most this long (OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT)
  double file_max_mb = 512.0;         ///< a file source is decoded into memory up to this size

  // controls (V4L2): auto off by default, so demonstrations and deployment see the same colours.
  // -1: keep the device's current value (still fixed once auto is off).
  bool auto_exposure = false;
  int exposure = -1;         ///< exposure_time_absolute, units of 100 us
  bool auto_white_balance = false;
  int white_balance_k = -1;  ///< white_balance_temperature [K]
  int gain = -1;
  bool auto_focus = false;
  int focus = -1;            ///< focus_absolute

  // output: what is published (what the policy was trained on)
  int width = 128;
  int height = 128;
  std::string format = "rgb8";  ///< rgb8 | bgr8 | mono8
  std::vector<double> crop;     ///< [x, y, w, h] in capture pixels; empty: `fit` decides
  std::string fit = "crop";     ///< crop: centre-crop to the output's aspect ratio; stretch: whole frame

  // timing
  double max_age_ms = 100.0;     ///< older than this when it would be published: dropped_stale
  std::string stamp = "driver";  ///< driver: V4L2 buffer timestamp; read: read time - stamp_offset_ms
  double stamp_offset_ms = 0.0;  ///< subtracted from every stamp: known exposure / transfer delay

  // recovery
  double backoff_initial_ms = 250.0;
  double backoff_max_ms = 8000.0;
  int max_read_failures = 3;  ///< consecutive empty reads that count as a broken source
};

/// The process: which cameras run and how often status goes out.
struct CameraProcessConfig {
  std::vector<std::string> names{"wrist"};
  double status_rate_hz = 1.0;
  int opencv_threads = 0;  ///< cv::setNumThreads: 0 = serial (small frames; keeps the path allocation-free)
  bool realtime = false;   ///< SCHED_FIFO for the camera threads (no mlockall: file sources can be large)
  int realtime_priority = 40;  ///< below the drivers' bus cycle (80): the arm comes first
  CameraConfig wrist;
  CameraConfig front;

  CameraProcessConfig();
  /// The configs of the cameras in `names`, in that order.
  std::vector<CameraConfig> selected() const;
};

/// The camera names gap-camera knows and their channels (the same as gap-sim's).
const char* camera_channel(const std::string& name) noexcept;

/// Bind every key to `config`.
void bind_camera_config(ConfigSchema& schema, CameraProcessConfig* config);

/// Checks the schema cannot express (names, source syntax, crop inside the capture,
/// backoff order). @throws ConfigError naming `source_name` (the file or "defaults") and the key.
void validate_camera_config(const CameraProcessConfig& config, const std::string& source_name);

}  // namespace gap::camera
