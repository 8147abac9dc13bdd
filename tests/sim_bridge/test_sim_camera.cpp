// Offscreen cameras (OSMesa): frames are not blank, change when an object moves or a visual
// perturbation is applied, and go out on CAMERA_WRIST / CAMERA_FRONT at 10 Hz of sim time.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "gap/common/channels.hpp"
#include "sim_test_util.hpp"

namespace {

double stddev(const gap::image_t& img) {
  double sum = 0, sq = 0;
  for (uint8_t v : img.data) {
    sum += v;
    sq += static_cast<double>(v) * v;
  }
  const double n = static_cast<double>(img.data.size());
  return std::sqrt(std::max(0.0, sq / n - (sum / n) * (sum / n)));
}

size_t changed_pixels(const gap::image_t& a, const gap::image_t& b) {
  size_t n = 0;
  for (size_t i = 0; i + 2 < a.data.size(); i += 3) {
    const int d = std::abs(a.data[i] - b.data[i]) + std::abs(a.data[i + 1] - b.data[i + 1]) +
                  std::abs(a.data[i + 2] - b.data[i + 2]);
    n += d > 30 ? 1 : 0;
  }
  return n;
}

// GAP_SIM_DUMP_DIR=dir: write the frames as PPM files for a person to look at.
void dump(const gap::image_t& img, const char* name) {
  const char* dir = std::getenv("GAP_SIM_DUMP_DIR");
  if (dir == nullptr) return;
  FILE* f = std::fopen((std::string(dir) + "/" + name + ".ppm").c_str(), "wb");
  if (f == nullptr) return;
  std::fprintf(f, "P6\n%d %d\n255\n", img.width, img.height);
  std::fwrite(img.data.data(), 1, img.data.size(), f);
  std::fclose(f);
}

}  // namespace

TEST_CASE("camera frames are not blank and change when an object moves") {
  const auto robot = gap::sim_bridge::testing::robot();
  gap::sim_bridge::SimWorld world(robot, gap::sim_bridge::testing::config().models_dir);
  gap::sim_bridge::ResetRequest r;
  r.task = "pick_place";
  r.seed = 4;
  world.reset(r);
  gap::sim_bridge::CameraConfig cc;
  gap::sim_bridge::CameraRig rig(cc, gap::sim_bridge::osmesa_context_factory());
  REQUIRE(rig.count() == 2);
  gap::image_t wrist0, front0, wrist1, front1;
  rig.render(world, 0, &wrist0);
  rig.render(world, 1, &front0);
  for (const auto* img : {&wrist0, &front0}) {
    CHECK(img->width == 128);
    CHECK(img->height == 128);
    CHECK(img->pixel_format == +gap::image_t::FORMAT_RGB8);
    CHECK(img->size == 128 * 128 * 3);
    CHECK(img->data.size() == static_cast<size_t>(img->size));
    CHECK(stddev(*img) > 10.0);  // a scene, not a uniform colour
  }
  CHECK(changed_pixels(wrist0, front0) > 1000);  // two different viewpoints
  dump(wrist0, "wrist0");
  dump(front0, "front0");

  // Move the cylinder: the front view changes where it was and where it is now.
  std::array<double, 3> p{};
  std::array<double, 4> q{};
  world.body_pose("cylinder", &p, &q);
  world.set_body_pose("cylinder", {p[0] + 0.08, p[1] + 0.10, p[2]}, q);
  rig.render(world, 1, &front1);
  const size_t moved = changed_pixels(front0, front1);
  CHECK(moved > 30);
  CHECK(moved < 128 * 128 / 2);
  // Rendering the same state twice gives the same image.
  gap::image_t again;
  rig.render(world, 1, &again);
  CHECK(again.data == front1.data);

  // Moving the arm changes the wrist view.
  world.set_arm_q({0.3, 0.3, 0.2, 0, 0.4, 0.5}, 0.2);
  rig.render(world, 0, &wrist1);
  CHECK(changed_pixels(wrist0, wrist1) > 200);

  // A table-colour perturbation changes much of the front view.
  r.perturbation = gap::sim_bridge::Perturbation::kTableColor;
  world.reset(r);
  gap::image_t tinted;
  rig.render(world, 1, &tinted);
  r.perturbation = gap::sim_bridge::Perturbation::kNone;
  world.reset(r);
  gap::image_t plain;
  rig.render(world, 1, &plain);
  CHECK(changed_pixels(plain, tinted) > 2000);
  dump(tinted, "front_table_color");
  dump(wrist1, "wrist1");
  CHECK(plain.data == front0.data);  // the perturbation is undone by the next reset
}

TEST_CASE("SimNode publishes CAMERA_WRIST and CAMERA_FRONT at the camera rate of sim time") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.camera.enabled = true;
  gap::sim_bridge::SimNode sim(node, robot, cfg, gap::sim_bridge::osmesa_context_factory());
  gap::QueuedSubscription<gap::image_t> wrist(node, gap::channels::kCameraWrist, 100);
  gap::QueuedSubscription<gap::image_t> front(node, gap::channels::kCameraFront, 100);
  for (int k = 0; k < 1000; ++k) sim.lockstep_tick(1);
  node.handle_pending();
  CHECK(wrist.size() == 10);  // t = 0, 0.1, ..., 0.9 s
  CHECK(front.size() == 10);
  REQUIRE_FALSE(front.empty());
  CHECK(front.front().camera == "front");
  CHECK(front.front().utime == 0);
}

TEST_CASE("realtime clock renders in a thread of its own and still publishes frames") {
  gap::LcmNode node("memq://");
  const auto robot = gap::sim_bridge::testing::robot();
  auto cfg = gap::sim_bridge::testing::config();
  cfg.camera.enabled = true;
  cfg.clock = "realtime";
  gap::sim_bridge::SimNode sim(node, robot, cfg, gap::sim_bridge::osmesa_context_factory());
  gap::QueuedSubscription<gap::image_t> front(node, gap::channels::kCameraFront, 100);
  // Drive the ticks by hand (no pacing); wait for the asynchronous frames by condition.
  for (int k = 0; k < 50; ++k) {
    sim.publish();
    sim.advance();
  }
  for (int i = 0; i < 1000 && front.empty(); ++i) node.handle_for(10);
  REQUIRE_FALSE(front.empty());
  CHECK(front.front().width == 128);
  CHECK(front.front().utime == 0);
  CHECK(stddev(front.front()) > 10.0);
}
