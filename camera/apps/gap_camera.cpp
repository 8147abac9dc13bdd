// gap-camera: V4L2 cameras (or a file / synthetic source) -> CAMERA_WRIST / CAMERA_FRONT
// image_t, stamped on CLOCK_MONOTONIC like ARM_STATE; CAMERA_STATUS ~1 Hz. docs/camera.md.
#include <string>

#include "gap/camera/camera_config.hpp"
#include "gap/camera/camera_stream.hpp"
#include "gap/common/app.hpp"

int main(int argc, char** argv) {
  namespace gc = gap::camera;
  CLI::App app{
      "gap-camera: publishes camera frames as image_t on CAMERA_WRIST / CAMERA_FRONT, exactly as gap-sim does, "
      "stamped with the capture time on CLOCK_MONOTONIC (the arm drivers' ARM_STATE clock). Sources: a V4L2 device "
      "(v4l2:/dev/v4l/by-id/..., fixed exposure and white balance), file:VIDEO_OR_IMAGE_FOLDER, synthetic:bars|checker. "
      "A failing camera is re-opened with backoff; counters on CAMERA_STATUS (~1 Hz).",
      "gap-camera"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  std::string camera;
  double duration_s = 0.0;
  bool realtime = false;
  app.add_option("--camera", camera, "run only this camera (wrist | front): camera.names = [NAME]");
  app.add_option("--duration", duration_s, "stop after this many seconds (0: until SIGINT / SIGTERM)")
      ->check(CLI::Range(0.0, 1e9));
  app.add_flag("--realtime", realtime, "SCHED_FIFO for the camera threads (camera.realtime = true)");
  gc::CameraProcessConfig config;
  gap::ConfigSchema schema;
  gc::bind_camera_config(schema, &config);
  app.footer("Configuration keys (--config FILE, --set key=value):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() {
    if (realtime) options.overrides.push_back("camera.realtime=true");
    if (!camera.empty()) options.overrides.push_back("camera.names=[\"" + camera + "\"]");
    if (!gap::apply_standard_options(options, schema)) return 0;
    gc::validate_camera_config(config, options.config_file.empty() ? "defaults" : options.config_file);
    return gc::run_cameras(config, options, schema.base_dir(), duration_s);
  });
}
