// gap-infer on a small trained checkpoint: valid chunks at the policy rate with the right
// stamps, nothing on stale input, never NaN; and the real gap-infer process over udpm.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/image_t.hpp>
#include <gap/infer_status_t.hpp>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <thread>

#include "gap/common/channels.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/infer_node.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"

using namespace gap::inference;
namespace fs = std::filesystem;

namespace {

/// One synthetic checkpoint for all test processes of this binary, rebuilt whenever the
/// binary is newer (ctest runs each case in its own process).
const std::string& checkpoint() {
  static const std::string path = [] {
    const fs::path dir = fs::path(GAP_BINARY_DIR) / "test-data" / "inference";
    const fs::path ckpt = dir / "cpu-small.ckpt";
    const fs::path self = fs::canonical("/proc/self/exe");
    std::error_code ec;
    if (fs::exists(ckpt, ec) && fs::last_write_time(ckpt, ec) > fs::last_write_time(self, ec)) return ckpt.string();
    const fs::path tmp = dir / ("build-" + std::to_string(getpid()));
    const std::string built = make_synthetic_checkpoint(tmp.string(), SyntheticCheckpointOptions{});
    fs::rename(built, ckpt);  // atomic: a parallel process sees the old file or the new one
    fs::remove_all(tmp, ec);
    return ckpt.string();
  }();
  return path;
}

gap::arm_state_t state_at(int64_t utime) {
  gap::arm_state_t s{};
  s.utime = utime;
  s.num_joints = 6;
  s.q.assign(6, 0.0);
  s.dq.assign(6, 0.0);
  s.tau.assign(6, 0.0);
  s.ee_position[0] = 0.3;
  s.ee_position[2] = 0.35;
  s.ee_orientation[1] = 1.0;
  s.gripper = 1.0;
  return s;
}

gap::image_t frame(const std::string& camera, int64_t utime) {
  gap::image_t img{};
  img.utime = utime;
  img.camera = camera;
  img.width = 128;
  img.height = 128;
  img.row_stride = 128 * 3;
  img.pixel_format = gap::image_t::FORMAT_RGB8;
  img.size = 128 * 128 * 3;
  img.data.resize(static_cast<size_t>(img.size));
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<uint8_t>((i + static_cast<size_t>(utime / 1000)) & 0xff);
  return img;
}

}  // namespace

TEST_CASE("a trained checkpoint publishes valid chunks at 10 Hz with the observation's stamp", "[infer][checkpoint]") {
  auto backends = load_checkpoint(checkpoint(), "cpu", 2);
  REQUIRE(backends.policy);
  const int H = backends.policy->history();
  const int L = backends.policy->horizon();
  CHECK(H == 5);
  CHECK(L == 9);
  REQUIRE(backends.policy->cameras().size() == 2);

  gap::LcmNode node("memq://");
  InferConfig cfg;
  cfg.synchronous = true;
  InferNode infer(node, std::move(backends.policy), std::move(backends.phase), cfg);
  gap::QueuedSubscription<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 1000);
  gap::Publisher<gap::arm_state_t> states(node, gap::channels::kArmState);
  gap::Publisher<gap::image_t> wrist(node, "CAMERA_WRIST"), front(node, "CAMERA_FRONT");
  int64_t t = 0;
  auto run_ms = [&](int ms, bool cameras) {
    for (int i = 0; i < ms; ++i, t += 1000) {
      if (cameras && t % 100000 == 0) {
        auto w = frame("wrist", t), f = frame("front", t);
        wrist.publish(&w);
        front.publish(&f);
      }
      auto s = state_at(t);
      states.publish(&s);
      node.handle_pending();
    }
  };
  run_ms(2000, true);
  std::vector<gap::action_chunk_t> got;
  gap::action_chunk_t c{};
  while (chunks.pop_into(&c)) got.push_back(c);
  // 20 ticks; the first chunk needs H = 5 observations.
  REQUIRE(got.size() == static_cast<size_t>(20 - H + 1));
  for (size_t i = 0; i < got.size(); ++i) {
    CHECK(got[i].obs_utime == static_cast<int64_t>((H - 1 + i) * 100000));
    CHECK(got[i].horizon == L);
    CHECK(got[i].kind == +gap::action_chunk_t::KIND_EE_ABSOLUTE);
    for (int k = 0; k < L; ++k) {
      for (double v : got[i].position[static_cast<size_t>(k)]) CHECK(std::isfinite(v));
      double n = 0;
      for (double v : got[i].orientation[static_cast<size_t>(k)]) n += v * v;
      CHECK(std::sqrt(n) == Approx(1.0));
      CHECK(got[i].gripper[static_cast<size_t>(k)] >= 0.0);
      CHECK(got[i].gripper[static_cast<size_t>(k)] <= 1.0);
    }
  }
  // Cameras stop: chunks stop once the frames are stale.
  run_ms(1000, false);
  int late = 0;
  while (chunks.pop_into(&c)) {
    CHECK(c.obs_utime - 1900000 <= 250000);
    ++late;
  }
  CHECK(late <= 2);
  CHECK(infer.status().skipped_stale >= 7);
}

TEST_CASE("the gap-infer process over udpm publishes chunks and status", "[infer][checkpoint][process]") {
  const std::string url = "udpm://239.255.76.67:" + std::to_string(30000 + getpid() % 20000) + "?ttl=0";
  const std::string ckpt = checkpoint();
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string bin = std::string(GAP_BINARY_DIR) + "/bin/gap-infer";
    execl(bin.c_str(), bin.c_str(), "--checkpoint", ckpt.c_str(), "--lcm-url", url.c_str(), "--log-level", "warn",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  gap::LcmNode node(url);
  gap::QueuedSubscription<gap::action_chunk_t> chunks(node, gap::channels::kPolicyAction, 1000);
  gap::LatestSubscription<gap::infer_status_t> status(node, gap::channels::kInferStatus);
  gap::Publisher<gap::arm_state_t> states(node, gap::channels::kArmState);
  gap::Publisher<gap::image_t> wrist(node, "CAMERA_WRIST"), front(node, "CAMERA_FRONT");
  // Wait (generously) until the process is up: it publishes INFER_STATUS while idle.
  for (int i = 0; i < 600 && status.latest() == nullptr; ++i) node.handle_for(100);
  REQUIRE(status.latest() != nullptr);
  // Stream about 3 s of ARM_STATE at roughly 1 kHz of wall time (sim time = 1 ms per state).
  int64_t t = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 3000; ++i, t += 1000) {
    if (t % 100000 == 0) {
      auto w = frame("wrist", t), f = frame("front", t);
      wrist.publish(&w);
      front.publish(&f);
    }
    auto s = state_at(t);
    states.publish(&s);
    std::this_thread::sleep_until(start + std::chrono::microseconds(t));
    node.handle_for(0);
  }
  for (int i = 0; i < 20; ++i) node.handle_for(50);
  kill(pid, SIGTERM);
  int st = 0;
  waitpid(pid, &st, 0);
  CHECK(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 0);
  int n = 0, on_grid = 0;
  int64_t previous = -1;
  gap::action_chunk_t c{};
  while (chunks.pop_into(&c)) {
    ++n;
    // Each chunk belongs to one of the states streamed, in order. Ticks fall on the 100 ms
    // grid of state time unless the grid's state was lost (udpm under load drops a datagram
    // now and then): then the tick is the next state received, a few ms later.
    CHECK(c.obs_utime % 1000 == 0);
    CHECK(c.obs_utime >= 0);
    CHECK(c.obs_utime < t);
    CHECK(c.obs_utime > previous);
    previous = c.obs_utime;
    on_grid += c.obs_utime % 100000 == 0;
    for (const auto& p : c.position)
      for (double v : p) CHECK(std::isfinite(v));
  }
  INFO(on_grid << " of " << n << " chunks on the 100 ms grid");
  // Wall-clock hiccups may cost a few ticks (counted as overruns), but chunks flow.
  CHECK(n >= 5);
  REQUIRE(status.latest() != nullptr);
  CHECK(status.latest()->ticks >= 20);
}
