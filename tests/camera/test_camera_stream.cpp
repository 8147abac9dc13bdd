// CameraStream over memq:// in virtual time: frames, stamps, stale drops, re-opening.
#include <catch2/catch.hpp>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include "camera_test_util.hpp"
#include "gap/camera/camera_stream.hpp"
#include "gap/common/channels.hpp"

namespace fs = std::filesystem;
using gap::camera::CameraConfig;
using gap::camera::CameraStream;
using gap::camera::ManualTimebase;
using gap::camera::testing::Script;
using gap::camera::testing::ScriptedSource;

namespace {

using SourceFactory = std::function<std::unique_ptr<gap::camera::FrameSource>(gap::camera::Timebase&)>;

struct Rig {
  explicit Rig(const CameraConfig& c, const SourceFactory& factory = nullptr, double status_hz = 1.0)
      : node("memq://"),
        images(node, gap::camera::camera_channel(c.name), 100000),
        statuses(node, gap::channels::kCameraStatus, 1000),
        stream(node, c, factory ? factory(timebase) : gap::camera::make_source(c, timebase), timebase, status_hz) {}
  /// step() n times; every published frame is checked and kept.
  void steps(int n) {
    for (int i = 0; i < n; ++i) {
      stream.step();
      node.handle_pending();
      while (!images.empty()) {
        frames.emplace_back();
        images.pop_into(&frames.back());
      }
    }
  }
  ManualTimebase timebase;
  gap::LcmNode node;
  gap::QueuedSubscription<gap::image_t> images;
  gap::QueuedSubscription<gap::camera_status_t> statuses;
  CameraStream stream;
  std::vector<gap::image_t> frames;
};

CameraConfig synthetic(const std::string& pattern = "bars") {
  CameraConfig c;
  c.source = "synthetic:" + pattern;
  c.capture_width = 320;
  c.capture_height = 240;
  return c;
}

std::string scratch_dir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("gap_camera_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

void check_monotonic(const std::vector<gap::image_t>& frames) {
  for (size_t i = 1; i < frames.size(); ++i) {
    INFO("frame " << i);
    CHECK(frames[i].utime > frames[i - 1].utime);
    CHECK(frames[i].seq == frames[i - 1].seq + 1);
  }
}

}  // namespace

TEST_CASE("synthetic source: correctly sized rgb8 frames on CAMERA_WRIST at the configured rate and moving") {
  Rig rig(synthetic());
  rig.steps(61);  // the first step opens
  REQUIRE(rig.frames.size() == 60);
  for (const auto& f : rig.frames) {
    CHECK(f.camera == "wrist");
    CHECK(f.width == 128);
    CHECK(f.height == 128);
    CHECK(f.pixel_format == +gap::image_t::FORMAT_RGB8);
    CHECK(f.row_stride == 3 * 128);
    CHECK(f.size == 3 * 128 * 128);
    CHECK(f.data.size() == static_cast<size_t>(f.size));
  }
  check_monotonic(rig.frames);
  // 30 Hz in the timebase's time, exactly (virtual time).
  CHECK(rig.frames.back().utime - rig.frames.front().utime == 59 * 33'333);
  CHECK(rig.frames[0].data != rig.frames[1].data);  // the pattern moves
  CHECK(rig.stream.counters().published == 60);
  CHECK(rig.stream.counters().dropped_stale == 0);
  CHECK(rig.stream.streaming());
}

TEST_CASE("the front camera publishes on CAMERA_FRONT - mono8 and bgr8 and explicit crops have the right shape") {
  CameraConfig c = synthetic("checker");
  c.name = "front";
  c.format = "mono8";
  c.width = 96;
  c.height = 72;
  {
    Rig rig(c);
    rig.steps(6);
    REQUIRE(rig.frames.size() == 5);
    CHECK(rig.frames[0].camera == "front");
    CHECK(rig.frames[0].pixel_format == +gap::image_t::FORMAT_MONO8);
    CHECK(rig.frames[0].size == 96 * 72);
    CHECK(rig.frames[0].row_stride == 96);
    CHECK(rig.frames[0].data != rig.frames[1].data);
  }
  c.format = "bgr8";
  c.crop = {10, 20, 96, 72};  // exactly the output size: no resize
  {
    Rig rig(c);
    rig.steps(3);
    REQUIRE(rig.frames.size() == 2);
    CHECK(rig.frames[0].pixel_format == +gap::image_t::FORMAT_BGR8);
    CHECK(rig.frames[0].size == 3 * 96 * 72);
  }
}

TEST_CASE("rgb8 output is the source's BGR swapped - centre crop keeps the aspect ratio") {
  // Folder of one 200x100 image: left half blue, right half red (BGR). Output 50x50 with
  // fit = crop takes the centre 100x100: half blue, half red; stretch would too, but squashed.
  const std::string dir = scratch_dir("colour");
  cv::Mat img(100, 200, CV_8UC3, cv::Scalar(255, 0, 0));
  img(cv::Rect(100, 0, 100, 100)).setTo(cv::Scalar(0, 0, 255));
  REQUIRE(cv::imwrite(dir + "/a.png", img));
  CameraConfig c;
  c.source = "file:" + dir;
  c.width = 50;
  c.height = 50;
  Rig rig(c);
  rig.steps(2);
  REQUIRE(rig.frames.size() == 1);
  const auto& d = rig.frames[0].data;
  auto px = [&](int x, int y, int ch) { return d[static_cast<size_t>(3 * (50 * y + x) + ch)]; };
  CHECK(px(5, 25, 2) == 255);  // left: blue -> B is channel 2 in RGB
  CHECK(px(5, 25, 0) == 0);
  CHECK(px(45, 25, 0) == 255);  // right: red -> R is channel 0
  CHECK(px(45, 25, 2) == 0);
  fs::remove_all(dir);
}

TEST_CASE("file source: an image folder plays in name order and loops") {
  const std::string dir = scratch_dir("folder");
  for (int i = 0; i < 5; ++i) {
    cv::Mat img(240, 320, CV_8UC3, cv::Scalar(10 + 40 * i, 20, 30));
    REQUIRE(cv::imwrite(dir + "/frame_" + std::to_string(i) + ".png", img));
  }
  std::ofstream(dir + "/notes.txt") << "not an image: skipped";
  CameraConfig c;
  c.source = "file:" + dir;
  c.format = "bgr8";
  c.width = 64;
  c.height = 48;
  Rig rig(c);
  rig.steps(13);
  REQUIRE(rig.frames.size() == 12);
  for (size_t k = 0; k < rig.frames.size(); ++k) {
    INFO("frame " << k);
    CHECK(rig.frames[k].width == 64);
    CHECK(rig.frames[k].height == 48);
    CHECK(rig.frames[k].data[0] == 10 + 40 * (k % 5));  // B of the first pixel
  }
  check_monotonic(rig.frames);
  fs::remove_all(dir);
}

TEST_CASE("file source: a video file (MJPG AVI) is decoded at open and loops") {
  const std::string dir = scratch_dir("video");
  const std::string path = dir + "/clip.avi";
  {
    cv::VideoWriter w(path, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30.0, cv::Size(160, 120));
    REQUIRE(w.isOpened());
    for (int i = 0; i < 10; ++i) w.write(cv::Mat(120, 160, CV_8UC3, cv::Scalar(20 * i, 100, 200 - 20 * i)));
  }
  CameraConfig c;
  c.source = "file:" + path;
  c.format = "bgr8";
  c.width = 80;
  c.height = 60;
  c.fit = "stretch";
  Rig rig(c);
  rig.steps(21);
  REQUIRE(rig.frames.size() == 20);
  CHECK(std::abs(int(rig.frames[3].data[0]) - 60) <= 4);   // JPEG: close, not exact
  CHECK(std::abs(int(rig.frames[13].data[0]) - 60) <= 4);  // looped
  CHECK(rig.frames[0].width == 80);
  check_monotonic(rig.frames);
  fs::remove_all(dir);
}

TEST_CASE("a frame older than timing.max_age_ms is counted as dropped_stale and never published") {
  SECTION("every frame too old (stamp offset 150 ms, bound 100 ms)") {
    CameraConfig c = synthetic();
    c.stamp_offset_ms = 150;
    c.max_age_ms = 100;
    Rig rig(c);
    rig.steps(31);
    CHECK(rig.frames.empty());
    CHECK(rig.stream.counters().frames_captured == 30);
    CHECK(rig.stream.counters().dropped_stale == 30);
    CHECK(rig.stream.counters().published == 0);
  }
  SECTION("the offset moves the stamps back; within the bound they go out") {
    CameraConfig c = synthetic();
    c.stamp_offset_ms = 50;
    Rig rig(c);
    rig.steps(11);
    REQUIRE(rig.frames.size() == 10);
    CHECK(rig.stream.counters().dropped_stale == 0);
  }
}

/// A scripted source built inside the rig (it needs the rig's timebase); `*out` observes it.
SourceFactory scripted(const Script& script, ScriptedSource** out) {
  return [script, out](gap::camera::Timebase& tb) {
    auto src = std::make_unique<ScriptedSource>(script, tb);
    *out = src.get();
    return src;
  };
}

TEST_CASE("scripted lag: stale frames and repeated stamps are dropped and counted") {
  CameraConfig c;
  c.max_age_ms = 100;
  Script s;
  s.lag_us = {5'000, 200'000, 5'000, 5'000 + 33'333};  // the 4th frame repeats the 3rd's stamp
  ScriptedSource* src = nullptr;
  Rig rig(c, scripted(s, &src));
  rig.steps(1 + 40);
  CHECK(src->total_frames == 40);
  CHECK(rig.stream.counters().dropped_stale == 20);
  CHECK(rig.stream.counters().published == 20);
  REQUIRE(rig.frames.size() == 20);
  check_monotonic(rig.frames);
  for (const auto& f : rig.frames) CHECK(rig.timebase.now_us() - f.utime >= 0);
}

TEST_CASE("a camera that unplugs is re-opened with exponential backoff and counted then streams again") {
  CameraConfig c;
  c.backoff_initial_ms = 100;
  c.backoff_max_ms = 1000;
  Script s;
  s.frames_per_open = 10;               // unplugs after 10 frames, every time
  s.failing_opens_after_failure = 5;    // and is gone for 5 attempts
  ScriptedSource* src = nullptr;
  Rig rig(c, scripted(s, &src));
  // Enough steps for: open, 10 frames, failure, 5 failed opens (100+200+400+800+1000 ms), open, 10 frames, ...
  int steps = 0;
  while (rig.stream.counters().reopen_count < 2 && steps < 10000) {
    rig.steps(1);
    ++steps;
  }
  REQUIRE(rig.stream.counters().reopen_count == 2);
  CHECK(rig.stream.counters().open_failures == 10);
  CHECK(rig.stream.counters().published == 20);
  CHECK(src->closes >= 2 + 10);
  // Attempt times after the first failure: the gaps double from 100 ms and stop at 1000 ms.
  REQUIRE(src->open_times.size() >= 7);
  std::vector<int64_t> gaps;
  for (size_t i = 2; i < 7; ++i) gaps.push_back(src->open_times[i] - src->open_times[i - 1]);
  CHECK(gaps == std::vector<int64_t>{200'000, 400'000, 800'000, 1'000'000, 1'000'000});
  CHECK(rig.stream.last_error() == "scripted open failure");
  // After a frame the backoff starts from the beginning again.
  rig.steps(3);
  CHECK(rig.stream.backoff_us() == 100'000);
  check_monotonic(rig.frames);
}

TEST_CASE("repeated empty reads count as a failure: the source is re-opened") {
  CameraConfig c;
  c.max_read_failures = 3;
  Script s;
  s.empty_reads_after = 5;
  ScriptedSource* src = nullptr;
  Rig rig(c, scripted(s, &src));
  rig.steps(1 + 5 + 3);  // open, 5 frames, 3 empty reads -> closed
  CHECK(rig.stream.counters().read_failures == 3);
  CHECK_FALSE(rig.stream.streaming());
  CHECK_THAT(rig.stream.last_error(), Catch::Contains("scripted empty frame"));
  rig.steps(20);
  CHECK(rig.stream.counters().reopen_count >= 1);
  CHECK(rig.stream.counters().published == 5);
}

TEST_CASE("a file source that is missing is retried with backoff and opens once it appears") {
  const std::string dir = scratch_dir("late");
  fs::remove_all(dir);
  CameraConfig c;
  c.source = "file:" + dir;
  c.backoff_initial_ms = 250;
  Rig rig(c);
  rig.steps(30);
  CHECK_FALSE(rig.stream.streaming());
  CHECK(rig.stream.counters().open_failures >= 3);
  CHECK_THAT(rig.stream.last_error(), Catch::Contains("does not exist"));
  const int64_t failures = rig.stream.counters().open_failures;
  fs::create_directories(dir);
  REQUIRE(cv::imwrite(dir + "/a.png", cv::Mat(48, 64, CV_8UC3, cv::Scalar(1, 2, 3))));
  rig.steps(200);
  CHECK(rig.stream.streaming());
  CHECK(rig.stream.counters().open_failures == failures);
  CHECK(rig.stream.counters().published > 0);
  CHECK(rig.stream.counters().reopen_count == 0);  // never open before: the first open, late
  fs::remove_all(dir);
}

TEST_CASE("a frame that does not fit output.crop is a failure with a clear error and no crash") {
  const std::string dir = scratch_dir("smallfile");
  REQUIRE(cv::imwrite(dir + "/a.png", cv::Mat(48, 64, CV_8UC3, cv::Scalar(1, 2, 3))));
  CameraConfig c;
  c.source = "file:" + dir;
  c.crop = {0, 0, 100, 100};
  Rig rig(c);
  rig.steps(5);
  CHECK(rig.stream.counters().published == 0);
  CHECK_THAT(rig.stream.last_error(), Catch::Contains("output.crop reaches outside the 64x48 frame"));
  fs::remove_all(dir);
}

TEST_CASE("CAMERA_STATUS about once a second with the counters and the rate and ages") {
  CameraConfig c = synthetic();
  Rig rig(c);
  rig.steps(1 + 30 * 3 + 1);  // a little over 3 s of virtual time
  std::vector<gap::camera_status_t> st;
  while (!rig.statuses.empty()) {
    st.emplace_back();
    rig.statuses.pop_into(&st.back());
  }
  REQUIRE(st.size() >= 3);
  const auto& last = st.back();
  CHECK(last.camera == "wrist");
  CHECK(last.channel == "CAMERA_WRIST");
  CHECK(last.source == "synthetic:bars");
  CHECK(last.state == +gap::camera_status_t::STATE_STREAMING);
  CHECK(last.stamp_source == +gap::camera_status_t::STAMP_SOURCE);
  CHECK(last.width == 128);
  CHECK(last.target_hz == 30.0);
  CHECK(last.rate_hz == Approx(30.0).margin(1.0));
  CHECK(last.published <= rig.stream.counters().published);
  CHECK(rig.stream.status_now().published == rig.stream.counters().published);
  CHECK(last.age_ms_max == 0.0);  // virtual time does not move while converting
  for (size_t i = 1; i < st.size(); ++i) CHECK(st[i].utime - st[i - 1].utime >= 1'000'000);
}

TEST_CASE("the resize is an area average: within 1 of cv::resize INTER_AREA") {
  const std::string dir = scratch_dir("area");
  cv::Mat img(480, 640, CV_8UC3);
  cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(256));
  cv::GaussianBlur(img, img, cv::Size(5, 5), 0);  // some structure besides noise
  REQUIRE(cv::imwrite(dir + "/a.png", img));
  struct Case {
    int w, h;
    std::string fit;
    cv::Rect roi;
  };
  for (const Case& k : {Case{128, 128, "crop", cv::Rect(80, 0, 480, 480)}, Case{320, 240, "stretch", cv::Rect(0, 0, 640, 480)},
                        Case{224, 168, "stretch", cv::Rect(0, 0, 640, 480)}, Case{100, 30, "crop", cv::Rect(0, 144, 640, 192)}}) {
    CameraConfig c;
    c.source = "file:" + dir;
    c.width = k.w;
    c.height = k.h;
    c.fit = k.fit;
    Rig rig(c);
    rig.steps(2);
    REQUIRE(rig.frames.size() == 1);
    cv::Mat expected, expected_rgb;
    cv::resize(img(k.roi), expected, cv::Size(k.w, k.h), 0, 0, cv::INTER_AREA);
    cv::cvtColor(expected, expected_rgb, cv::COLOR_BGR2RGB);
    const cv::Mat got(k.h, k.w, CV_8UC3, rig.frames[0].data.data());
    double max_diff = 0;
    cv::Mat diff;
    cv::absdiff(got, expected_rgb, diff);
    cv::minMaxLoc(diff.reshape(1), nullptr, &max_diff);
    INFO(k.w << "x" << k.h << " " << k.fit);
    CHECK(max_diff <= 1.0);
  }
  fs::remove_all(dir);
}

TEST_CASE("a V4L2 source that is missing or not a camera is retried with backoff and reported") {
  // No /dev/video* here: the open paths that do not need a device.
  for (const std::string& source : {std::string("v4l2:/dev/v4l/by-id/usb-gap-missing-video-index0"), std::string("/dev/null")}) {
    CameraConfig c;
    c.source = source;
    c.backoff_initial_ms = 100;
    Rig rig(c);
    rig.steps(20);  // 2 s of virtual time: attempts at 0, 100, 300, 700, 1500 ms
    INFO(source);
    CHECK_FALSE(rig.stream.streaming());
    CHECK(rig.stream.counters().open_failures == 5);
    CHECK(rig.stream.counters().published == 0);
    CHECK_THAT(rig.stream.last_error(), Catch::Contains(source == "/dev/null" ? "cannot open /dev/null" : "no such device"));
    CHECK(rig.stream.status_now().state == +gap::camera_status_t::STATE_BACKOFF);
  }
}
