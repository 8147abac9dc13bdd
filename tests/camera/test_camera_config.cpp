// gap-camera's configuration: schema + the checks it cannot express; the process exits 2.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <fstream>

#include "gap/camera/camera_config.hpp"
#include "run_process.hpp"

using gap::camera::CameraProcessConfig;

namespace {

/// Load `overrides` over the defaults and validate; the error text, "" if none.
std::string problem(const std::vector<std::string>& overrides) {
  CameraProcessConfig c;
  gap::ConfigSchema s;
  gap::camera::bind_camera_config(s, &c);
  try {
    s.load("", overrides);
    gap::camera::validate_camera_config(c, "test");
  } catch (const gap::ConfigError& e) {
    return e.what();
  }
  return "";
}

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/gap-camera";

}  // namespace

TEST_CASE("config/camera.toml loads and validates - defaults run the wrist camera") {
  CameraProcessConfig c;
  gap::ConfigSchema s;
  gap::camera::bind_camera_config(s, &c);
  s.load(std::string(GAP_SOURCE_DIR) + "/config/camera.toml");
  gap::camera::validate_camera_config(c, "camera.toml");
  REQUIRE(c.selected().size() == 1);
  CHECK(c.selected()[0].name == "wrist");
  CHECK(c.wrist.width == 128);
  CHECK(c.front.source == "synthetic:checker");
  CHECK_FALSE(c.wrist.auto_exposure);
  CHECK_FALSE(c.wrist.auto_white_balance);
}

TEST_CASE("configuration problems name the key") {
  CHECK(problem({}).empty());
  CHECK(problem({"camera.names=[\"wrist\",\"front\"]"}).empty());
  CHECK_THAT(problem({"camera.names=[]"}), Catch::Contains("camera.names"));
  CHECK_THAT(problem({"camera.names=[\"side\"]"}), Catch::Contains("unknown camera 'side'"));
  CHECK_THAT(problem({"camera.names=[\"wrist\",\"wrist\"]"}), Catch::Contains("named twice"));
  CHECK_THAT(problem({"camera.wrist.source=\"rtsp://x\""}), Catch::Contains("camera.wrist.source"));
  CHECK_THAT(problem({"camera.wrist.source=\"synthetic:plasma\""}), Catch::Contains("unknown synthetic pattern"));
  CHECK_THAT(problem({"camera.wrist.source=\"file:\""}), Catch::Contains("names nothing"));
  CHECK(problem({"camera.wrist.source=\"/dev/v4l/by-id/usb-cam-video-index0\""}).empty());
  CHECK_THAT(problem({"camera.wrist.output.crop=[1,2,3]"}), Catch::Contains("[x, y, w, h]"));
  CHECK_THAT(problem({"camera.wrist.output.crop=[600,0,100,100]"}), Catch::Contains("outside the 640x480"));
  CHECK(problem({"camera.wrist.output.crop=[80,0,480,480]"}).empty());
  CHECK_THAT(problem({"camera.wrist.reopen.backoff_initial_ms=9000"}), Catch::Contains("backoff_max_ms"));
  CHECK_THAT(problem({"camera.wrist.capture.rate_hz=0"}), Catch::Contains("camera.wrist.capture.rate_hz"));
  CHECK_THAT(problem({"camera.wrist.output.format=\"yuv\""}), Catch::Contains("camera.wrist.output.format"));
  CHECK_THAT(problem({"camera.wrist.capture.pixel_format=\"H264\""}), Catch::Contains("pixel_format"));
  // The front camera's section is checked only when it runs.
  CHECK(problem({"camera.front.source=\"bogus\""}).empty());
  CHECK_THAT(problem({"camera.names=[\"front\"]", "camera.front.source=\"bogus\""}), Catch::Contains("camera.front.source"));
}

TEST_CASE("gap-camera: --help and a short run exit 0 - configuration errors exit 2 with the reason", "[process]") {
  const auto help = gap::testing::run_process(kBin + " --help");
  CHECK(help.code == 0);
  CHECK_THAT(help.output, Catch::Contains("camera.wrist.timing.max_age_ms"));
  const auto run = gap::testing::run_process(kBin + " --lcm-url memq:// --duration 0.3 --config " +
                                             std::string(GAP_SOURCE_DIR) + "/config/camera.toml");
  CHECK(run.code == 0);
  CHECK_THAT(run.output, Catch::Contains("published"));
  const auto bad_key = gap::testing::run_process(kBin + " --lcm-url memq:// --set camera.wrist.exposure=5");
  CHECK(bad_key.code == 2);
  CHECK_THAT(bad_key.output, Catch::Contains("camera.wrist.exposure"));
  const auto bad_name = gap::testing::run_process(kBin + " --lcm-url memq:// --camera side");
  CHECK(bad_name.code == 2);
  CHECK_THAT(bad_name.output, Catch::Contains("unknown camera 'side'"));
  const std::string file = "/tmp/gap_camera_bad_" + std::to_string(getpid()) + ".toml";
  std::ofstream(file) << "[camera.wrist.output]\nwidth = 0\n";
  const auto bad_file = gap::testing::run_process(kBin + " --lcm-url memq:// --config " + file);
  CHECK(bad_file.code == 2);
  CHECK_THAT(bad_file.output, Catch::Contains("camera.wrist.output.width"));
  std::remove(file.c_str());
  const auto missing = gap::testing::run_process(kBin + " --config /nonexistent/camera.toml");
  CHECK(missing.code == 2);
}
