// gap-infer's node: tick timing in ARM_STATE time, stamps, history, missing and stale inputs,
// garbage on every channel, non-finite policy output, and the asynchronous overrun rules.
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <gap/phase_t.hpp>

#include <cmath>
#include <condition_variable>
#include <limits>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <thread>

#include "gap/common/channels.hpp"
#include "gap/inference/infer_node.hpp"

using namespace gap::inference;

namespace {

/// A deterministic policy for exercising the node: moves +x from the newest pose.
class LineBackend : public PolicyBackend {
 public:
  bool return_nan = false;
  bool gate = false;  // act() blocks until released
  std::mutex m;
  std::condition_variable cv;
  bool released = false;
  int calls = 0;
  std::vector<std::vector<int64_t>> seen_utimes;
  std::vector<double> seen_image_mean;

  std::string model_id() const override { return "line"; }
  std::string device() const override { return "cpu"; }
  int history() const override { return 3; }
  int horizon() const override { return 9; }
  double dt() const override { return 0.1; }
  std::vector<CameraInput> cameras() const override { return {{"wrist", 32, 24}}; }
  bool act(const std::vector<const Observation*>& h, std::vector<ChunkStep>* out) override {
    if (gate) {
      std::unique_lock<std::mutex> lock(m);
      cv.wait(lock, [&] { return released; });
    }
    std::lock_guard<std::mutex> lock(m);
    ++calls;
    std::vector<int64_t> u;
    for (auto* o : h) u.push_back(o->utime);
    seen_utimes.push_back(u);
    double sum = 0;
    for (uint8_t b : h.back()->images.at(0)) sum += b;
    seen_image_mean.push_back(sum / static_cast<double>(h.back()->images[0].size()));
    out->assign(9, ChunkStep{});
    for (int i = 0; i < 9; ++i) {
      (*out)[static_cast<size_t>(i)].position = {h.back()->ee_position[0] + 0.01 * (i + 1), h.back()->ee_position[1],
                                                 h.back()->ee_position[2]};
      (*out)[static_cast<size_t>(i)].orientation = h.back()->ee_orientation;
      (*out)[static_cast<size_t>(i)].gripper = 1.0;
    }
    if (return_nan) (*out)[4].position[1] = std::numeric_limits<double>::quiet_NaN();
    return true;
  }
};

class CountingPhase : public PhaseEstimator {
 public:
  int updates = 0;
  int resets = 0;
  int lag_ticks = 0;
  std::string model_id() const override { return "count"; }
  double update(const gap::trainer::State7&) override { return (++updates % 2) ? 0.25 : 0.75; }
  void reset() override { ++resets; }
  int lag() const override { return lag_ticks; }
};

gap::arm_state_t state_at(int64_t utime) {
  gap::arm_state_t s{};
  s.utime = utime;
  s.num_joints = 6;
  s.q.assign(6, 0.0);
  s.dq.assign(6, 0.0);
  s.tau.assign(6, 0.0);
  s.ee_position[0] = 0.3 + 1e-6 * static_cast<double>(utime) * 1e-3;
  s.ee_position[2] = 0.35;
  s.ee_orientation[1] = 1.0;  // tool down
  s.gripper = 1.0;
  return s;
}

gap::image_t frame_at(int64_t utime, uint8_t value) {
  gap::image_t img{};
  img.utime = utime;
  img.camera = "wrist";
  img.width = 64;
  img.height = 48;
  img.row_stride = 64 * 3;
  img.pixel_format = gap::image_t::FORMAT_RGB8;
  img.size = 64 * 48 * 3;
  img.data.assign(static_cast<size_t>(img.size), value);
  return img;
}

struct Rig {
  gap::LcmNode node{"memq://"};
  LineBackend* backend = nullptr;
  CountingPhase* phase = nullptr;
  std::unique_ptr<InferNode> infer;
  gap::QueuedSubscription<gap::action_chunk_t> chunks{node, gap::channels::kPolicyAction, 1000};
  gap::QueuedSubscription<gap::phase_t> phases{node, gap::channels::kPhase, 1000};
  gap::Publisher<gap::arm_state_t> state_pub{node, gap::channels::kArmState};
  gap::Publisher<gap::image_t> image_pub{node, "CAMERA_WRIST"};
  int64_t t = 0;  // us

  explicit Rig(bool synchronous = true, bool gate = false) {
    auto b = std::make_unique<LineBackend>();
    b->gate = gate;
    backend = b.get();
    auto p = std::make_unique<CountingPhase>();
    phase = p.get();
    InferConfig cfg;
    cfg.synchronous = synchronous;
    cfg.warmup_runs = gate ? 0 : 2;
    infer = std::make_unique<InferNode>(node, std::move(b), std::move(p), cfg);
  }
  /// Advance `ms` of sim time: ARM_STATE every ms, a camera frame every 100 ms when `camera`.
  void run_ms(int ms, bool camera = true, uint8_t value = 100) {
    for (int i = 0; i < ms; ++i) {
      if (camera && t % 100000 == 0) {
        auto f = frame_at(t, value);
        image_pub.publish(&f);
      }
      auto s = state_at(t);
      state_pub.publish(&s);
      node.handle_pending();
      infer->poll(gap::monotonic_us());
      t += 1000;
    }
  }
  std::vector<gap::action_chunk_t> take_chunks() {
    std::vector<gap::action_chunk_t> out;
    gap::action_chunk_t c{};
    while (chunks.pop_into(&c)) out.push_back(c);
    return out;
  }
};

}  // namespace

TEST_CASE("chunks at 10 Hz of ARM_STATE time, stamped with the observation", "[infer]") {
  Rig rig;
  rig.run_ms(1000);
  const auto chunks = rig.take_chunks();
  // Ticks at 0, 100, ..., 900 ms; the history (H = 3) is full from the third tick on.
  REQUIRE(chunks.size() == 8);
  for (size_t i = 0; i < chunks.size(); ++i) {
    const auto& c = chunks[i];
    CHECK(c.obs_utime == static_cast<int64_t>(200000 + 100000 * i));
    CHECK(c.horizon == 9);
    CHECK(c.dt == Approx(0.1));
    CHECK(c.kind == +gap::action_chunk_t::KIND_EE_ABSOLUTE);  // + : lcm-gen constants have no out-of-class definition
    CHECK(c.source == "policy:line");
    CHECK(c.seq == static_cast<int64_t>(i));
    const auto s = state_at(c.obs_utime);
    CHECK(c.position[0][0] == Approx(s.ee_position[0] + 0.01));
    CHECK(c.position[8][0] == Approx(s.ee_position[0] + 0.09));
    CHECK(std::abs(c.orientation[3][1]) == Approx(1.0));
    CHECK(c.gripper[0] == 1.0);
  }
  CHECK(chunks[0].session == chunks[7].session);
  // The policy saw the last three ticks, oldest first, and the camera frame (mean 100).
  REQUIRE(rig.backend->seen_utimes.size() >= 8);
  CHECK(rig.backend->seen_utimes.back() == std::vector<int64_t>{700000, 800000, 900000});
  CHECK(rig.backend->seen_image_mean.back() == Approx(100.0));
  // PHASE on every tick (this estimator has no lag), INFER_STATUS counts.
  CHECK(rig.phases.size() == 10);
  CHECK(rig.infer->status().ticks == 10);
  CHECK(rig.infer->status().published == 8);
  CHECK(rig.infer->status().skipped_missing == 0);
}

TEST_CASE("a phase estimate that trails by one tick is stamped with the previous tick", "[infer]") {
  Rig rig;
  rig.phase->lag_ticks = 1;
  rig.run_ms(500);
  std::vector<int64_t> stamps;
  gap::phase_t p{};
  while (rig.phases.pop_into(&p)) stamps.push_back(p.obs_utime);
  // Ticks at 0..400 ms: the first has no previous tick; then 0, 100, 200, 300.
  CHECK(stamps == std::vector<int64_t>{0, 100000, 200000, 300000});
}

TEST_CASE("missing and stale inputs publish nothing and are counted", "[infer]") {
  SECTION("no camera at all") {
    Rig rig;
    rig.run_ms(1000, /*camera=*/false);
    CHECK(rig.take_chunks().empty());
    CHECK(rig.infer->status().skipped_missing == 10);
  }
  SECTION("the camera stops: chunks stop once frames are older than allowed, and resume") {
    Rig rig;
    rig.run_ms(500);
    CHECK(rig.take_chunks().size() == 3);
    rig.run_ms(600, /*camera=*/false);  // newest frame at 400 ms
    auto during = rig.take_chunks();
    // Ticks at 500, 600 (frame age 100, 200 ms) still go out; from 700 ms (age 300) none.
    for (const auto& c : during) CHECK(c.obs_utime - 400000 <= 250000);
    CHECK(rig.infer->status().skipped_stale >= 4);
    rig.run_ms(500);
    auto after = rig.take_chunks();
    REQUIRE(!after.empty());
    // The history restarted: the first new chunk needs three fresh ticks.
    CHECK(after.front().obs_utime >= 1100000 + 200000);
  }
}

TEST_CASE("an EPISODE start and a jump back in time restart the history", "[infer]") {
  Rig rig;
  rig.run_ms(500);
  rig.take_chunks();
  gap::Publisher<gap::episode_t> ep(rig.node, gap::channels::kEpisode);
  gap::episode_t e{};
  e.event = gap::episode_t::EVENT_START;
  ep.publish(&e);
  rig.node.handle_pending();
  CHECK(rig.phase->resets >= 1);
  rig.run_ms(150);
  // The episode's first two ticks (500, 600 ms) act at once, the history padded with the
  // first observation as training pads it (docs/inference.md).
  const auto padded = rig.take_chunks();
  REQUIRE(padded.size() == 2);
  CHECK(padded[0].obs_utime == 500000);
  CHECK(rig.backend->seen_utimes.back() == std::vector<int64_t>{500000, 500000, 600000});
  rig.t = 0;  // a new session starts its clock again: no episode start, the history fills first
  const int resets = rig.phase->resets;
  rig.run_ms(300);
  CHECK(rig.phase->resets > resets);
  CHECK(rig.take_chunks().size() == 1);
}

TEST_CASE("garbage on every channel is counted, never a crash, never a bad chunk", "[infer]") {
  Rig rig;
  std::mt19937 rng(5);
  for (int round = 0; round < 20; ++round) {
    std::vector<uint8_t> junk(rng() % 300);
    for (auto& b : junk) b = static_cast<uint8_t>(rng());
    for (const char* ch : {gap::channels::kArmState, "CAMERA_WRIST", gap::channels::kEpisode})
      rig.node.lcm().publish(ch, junk.data(), static_cast<unsigned>(junk.size()));
    // Well-typed but malformed: a frame whose size disagrees with its header, a NaN pose.
    auto bad_frame = frame_at(rig.t, 7);
    bad_frame.width = 4000;
    rig.image_pub.publish(&bad_frame);
    auto bad_state = state_at(rig.t);
    bad_state.ee_position[1] = std::numeric_limits<double>::quiet_NaN();
    rig.state_pub.publish(&bad_state);
    rig.node.handle_pending();
    rig.run_ms(100);
  }
  const auto chunks = rig.take_chunks();
  CHECK(rig.infer->status().decode_failures > 40);
  for (const auto& c : chunks)
    for (const auto& p : c.position)
      for (double v : p) CHECK(std::isfinite(v));
}

TEST_CASE("a policy that outputs NaN publishes nothing", "[infer]") {
  Rig rig;
  rig.backend->return_nan = true;
  rig.run_ms(1000);
  CHECK(rig.take_chunks().empty());
  CHECK(rig.infer->status().published == 0);
}

TEST_CASE("asynchronous: ticks during a running inference are skipped, late results dropped", "[infer]") {
  Rig rig(/*synchronous=*/false, /*gate=*/true);
  rig.run_ms(210);   // ticks at 0, 100, 200: the third starts a job, which blocks
  rig.run_ms(300);   // ticks at 300, 400, 500 come while it runs: skipped, not queued
  CHECK(rig.infer->status().skipped_overrun == 3);
  {
    std::lock_guard<std::mutex> lock(rig.backend->m);
    rig.backend->released = true;
  }
  rig.backend->cv.notify_all();
  // Wait (generously) for the worker, pumping poll() without advancing sim time.
  for (int i = 0; i < 2000 && rig.backend->calls == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  for (int i = 0; i < 200 && rig.infer->status().skipped_stale == 0; ++i) {
    rig.infer->poll(gap::monotonic_us());
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  // The job came from the 200 ms observation and finished at 509 ms of ARM_STATE time:
  // older than max_result_age_ms (150), so it is dropped, not published.
  CHECK(rig.take_chunks().empty());
  CHECK(rig.infer->status().skipped_stale == 1);
  // From now on results are prompt (the gate stays open) and go out.
  for (int k = 0; k < 5; ++k) {
    rig.run_ms(100);
    for (int i = 0; i < 400 && rig.backend->calls < 2 + k; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    rig.infer->poll(gap::monotonic_us());
  }
  const auto chunks = rig.take_chunks();
  REQUIRE(!chunks.empty());
  // Published with the ARM_STATE time of publication: never older than max_result_age_ms.
  for (const auto& c : chunks) CHECK(c.utime - c.obs_utime <= 150000);
}

TEST_CASE("image conversion handles every pixel format and rejects malformed frames", "[infer]") {
  std::vector<uint8_t> out;
  auto rgb = frame_at(0, 0);
  for (int i = 0; i < rgb.size; i += 3) {
    rgb.data[static_cast<size_t>(i)] = 200;      // R
    rgb.data[static_cast<size_t>(i + 2)] = 10;   // B
  }
  REQUIRE(image_to_rgb(rgb, 32, 24, &out));
  REQUIRE(out.size() == 32 * 24 * 3);
  CHECK(out[0] == 200);
  CHECK(out[2] == 10);
  auto bgr = rgb;
  bgr.pixel_format = gap::image_t::FORMAT_BGR8;
  REQUIRE(image_to_rgb(bgr, 64, 48, &out));
  CHECK(out[0] == 10);
  CHECK(out[2] == 200);
  // JPEG and PNG from OpenCV's encoders (which take BGR).
  cv::Mat m(48, 64, CV_8UC3, cv::Scalar(10, 20, 200));
  for (const char* ext : {".png", ".jpg"}) {
    std::vector<uint8_t> enc;
    REQUIRE(cv::imencode(ext, m, enc));
    gap::image_t img{};
    img.pixel_format = std::string(ext) == ".png" ? gap::image_t::FORMAT_PNG : gap::image_t::FORMAT_JPEG;
    img.size = static_cast<int>(enc.size());
    img.data = enc;
    REQUIRE(image_to_rgb(img, 16, 12, &out));
    CHECK(std::abs(out[0] - 200) <= 3);
    CHECK(std::abs(out[2] - 10) <= 3);
  }
  auto mono = frame_at(0, 77);
  mono.pixel_format = gap::image_t::FORMAT_MONO8;
  mono.row_stride = 64;
  mono.size = 64 * 48;
  mono.data.resize(64 * 48);
  REQUIRE(image_to_rgb(mono, 8, 8, &out));
  CHECK(out[1] == 77);

  auto bad = frame_at(0, 1);
  bad.height = 1000;  // header promises more rows than the data holds
  CHECK(!image_to_rgb(bad, 8, 8, &out));
  bad = frame_at(0, 1);
  bad.size = 10;  // size disagrees with data
  CHECK(!image_to_rgb(bad, 8, 8, &out));
  bad = frame_at(0, 1);
  bad.pixel_format = 42;
  CHECK(!image_to_rgb(bad, 8, 8, &out));
  bad = frame_at(0, 1);
  bad.row_stride = 10;
  CHECK(!image_to_rgb(bad, 8, 8, &out));
  gap::image_t junk{};
  junk.pixel_format = gap::image_t::FORMAT_JPEG;
  junk.data.assign(100, 0xAB);
  junk.size = 100;
  CHECK(!image_to_rgb(junk, 8, 8, &out));
  CHECK(camera_channel("front") == "CAMERA_FRONT");
}
