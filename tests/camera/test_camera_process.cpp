// The gap-camera process over udpm (as on a robot PC): two cameras in one process, one of
// them failing, received by a subscriber here. Judged by counts, not by timing.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <thread>

#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "run_process.hpp"

#include <gap/camera_status_t.hpp>
#include <gap/image_t.hpp>

TEST_CASE("gap-camera over udpm: frames and CAMERA_STATUS arrive and a missing camera does not stop the other", "[process]") {
  const std::string url = "udpm://239.255.76.67:" + std::to_string(30000 + (getpid() * 5 + 3) % 20000) +
                          "?ttl=0&recv_buf_size=8388608";
  std::unique_ptr<gap::LcmNode> node;
  try {
    node = std::make_unique<gap::LcmNode>(url);
  } catch (const std::exception& e) {
    WARN("udpm unavailable here, skipping: " << e.what());
    return;
  }
  gap::QueuedSubscription<gap::image_t> wrist(*node, gap::channels::kCameraWrist, 1000);
  gap::QueuedSubscription<gap::camera_status_t> status(*node, gap::channels::kCameraStatus, 1000);
  const std::string cmd = std::string(GAP_BINARY_DIR) + "/bin/gap-camera --lcm-url '" + url +
                          "' --duration 2 --set 'camera.names=[\"wrist\",\"front\"]'" +
                          " --set camera.front.source=v4l2:/dev/v4l/by-id/gap-test-missing --set camera.wrist.output.width=96";
  gap::testing::ProcessResult result;
  std::thread child([&] { result = gap::testing::run_process(cmd); });
  std::vector<gap::image_t> frames;
  std::vector<gap::camera_status_t> statuses;
  for (int i = 0; i < 400 && (frames.size() < 20 || statuses.size() < 4); ++i) {
    node->handle_for(10);
    while (!wrist.empty()) {
      frames.emplace_back();
      wrist.pop_into(&frames.back());
    }
    while (!status.empty()) {
      statuses.emplace_back();
      status.pop_into(&statuses.back());
    }
  }
  child.join();
  CHECK(result.code == 0);
  REQUIRE(frames.size() >= 20);
  for (size_t i = 1; i < frames.size(); ++i) CHECK(frames[i].utime > frames[i - 1].utime);
  CHECK(frames[0].width == 96);
  CHECK(frames[0].height == 128);
  CHECK(frames[0].data.size() == static_cast<size_t>(3 * 96 * 128));
  bool front_reported = false;
  for (const auto& s : statuses)
    if (s.camera == "front") {
      front_reported = true;
      CHECK(s.state == +gap::camera_status_t::STATE_BACKOFF);
      CHECK(s.open_failures >= 1);
      CHECK_THAT(s.last_error, Catch::Contains("no such device"));
    }
  CHECK(front_reported);
  // The stamps are CLOCK_MONOTONIC, the ARM_STATE clock of the drivers: close to ours.
  CHECK(std::llabs(gap::monotonic_us() - frames.back().utime) < 10'000'000);
}
