// After start-up a frame costs no heap allocation: read, crop / resize / convert into the
// reused image_t, publish (udpm, what a deployed gap-camera uses: LCM's memq provider
// mallocs a copy of every message inside LCM), and the ~1 Hz CAMERA_STATUS. Counted per
// thread with gap_alloc_counter, in virtual time so every step is a frame.
#include <catch2/catch.hpp>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include <unistd.h>

#include <filesystem>

#include "alloc_counter.hpp"
#include "gap/camera/camera_stream.hpp"

namespace fs = std::filesystem;
using gap::camera::CameraConfig;

namespace {

/// Allocations of `counted` frames after `warmup` frames; -1 if udpm is unavailable here.
int64_t allocations_per_run(const CameraConfig& c, int warmup, int counted, int64_t* published) {
  cv::setNumThreads(0);  // as gap-camera (camera.opencv_threads = 0)
  const std::string url = "udpm://239.255.76.67:" + std::to_string(20000 + (getpid() * 3 + 11) % 20000) + "?ttl=0";
  std::unique_ptr<gap::LcmNode> node;
  try {
    node = std::make_unique<gap::LcmNode>(url);
  } catch (const std::exception& e) {
    WARN("udpm unavailable here, skipping: " << e.what());
    return -1;
  }
  gap::camera::ManualTimebase timebase;
  gap::camera::CameraStream stream(*node, c, gap::camera::make_source(c, timebase), timebase, 1.0);
  for (int i = 0; i < 1 + warmup; ++i) stream.step();
  REQUIRE(stream.streaming());
  const int64_t before = stream.counters().published;
  gap::testing::AllocationCounter count;
  for (int i = 0; i < counted; ++i) stream.step();
  const int64_t n = static_cast<int64_t>(count.total());
  *published = stream.counters().published - before;
  return n;
}

}  // namespace

TEST_CASE("the counter sees allocations") {
  gap::testing::AllocationCounter c;
  auto* v = new std::string(100, 'x');
  delete v;
  CHECK(c.total() >= 1);
}

TEST_CASE("synthetic 640x480 to 128x128 rgb8 with status: no allocation per frame") {
  CameraConfig c;
  c.source = "synthetic:bars";
  int64_t published = 0;
  const int64_t n = allocations_per_run(c, 30, 300, &published);  // 10 s: ten status messages
  if (n < 0) return;
  CHECK(published == 300);
  CHECK(n == 0);
}

TEST_CASE("mono8 and bgr8 and crops and stretch: no allocation per frame") {
  std::vector<CameraConfig> configs(4);
  configs[0].format = "mono8";
  configs[1].format = "bgr8";
  configs[1].crop = {100, 50, 300, 300};
  configs[2].crop = {0, 0, 128, 128};
  configs[3].fit = "stretch";
  configs[3].width = 224;
  configs[3].height = 224;
  for (size_t i = 0; i < configs.size(); ++i) {
    configs[i].source = "synthetic:checker";
    int64_t published = 0;
    const int64_t n = allocations_per_run(configs[i], 30, 100, &published);
    if (n < 0) return;
    INFO("config " << i);
    CHECK(published == 100);
    CHECK(n == 0);
  }
}

TEST_CASE("file source (an image folder looping): no allocation per frame") {
  const fs::path dir = fs::temp_directory_path() / ("gap_camera_alloc_" + std::to_string(getpid()));
  fs::create_directories(dir);
  for (int i = 0; i < 4; ++i)
    REQUIRE(cv::imwrite((dir / ("f" + std::to_string(i) + ".png")).string(),
                        cv::Mat(480, 640, CV_8UC3, cv::Scalar(50 * i, 10, 20))));
  CameraConfig c;
  c.source = "file:" + dir.string();
  int64_t published = 0;
  const int64_t n = allocations_per_run(c, 30, 300, &published);
  fs::remove_all(dir);
  if (n < 0) return;
  CHECK(published == 300);
  CHECK(n == 0);
}
