// The dataset builder pairs by log order (docs/dataset-format.md, "Alignment"): a sample at
// obs_utime t uses the ARM_STATE with utime t and, per camera, the newest frame with
// utime <= t that was logged before that ARM_STATE; without an exact state it falls back to
// the newest state before t and the newest frame by utime, and counts it.
#include <catch2/catch.hpp>

#include <filesystem>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "pairing_log.hpp"

namespace fs = std::filesystem;
using namespace gap::trainer;

TEST_CASE("a frame logged after its tick's ARM_STATE belongs to the next tick, and with no exact state frames pair by utime") {
  const fs::path dir = fs::path(GAP_BINARY_DIR) / "tests" / "trainer_scratch" / "pairing";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto truth = gap::testing::pairing_log::write((dir / "a.lcmlog").string(), 2, /*inexact_tail=*/true);
  BuildOptions o;
  o.cameras = {{"wrist", "CAMERA_WRIST"}};
  o.image_width = gap::testing::pairing_log::kSide;
  o.image_height = gap::testing::pairing_log::kSide;
  const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), o);
  INFO(rep.to_text());
  REQUIRE(rep.episodes_kept == 2);
  int late = 0, dropped_first = 0;
  for (const auto& t : truth) {
    late += t.late_ticks;
    dropped_first += t.dropped_first;
  }
  REQUIRE(dropped_first == 1);  // episode 1's first frame came after its first state
  CHECK(rep.dropped.at("sample_state_inexact") == 2);  // one tail sample per episode
  CHECK(rep.dropped.at("sample_no_frame_yet") == 1);
  CHECK(rep.dropped.at("sample_frame_received_after_state") == static_cast<uint64_t>(late));
  const Dataset ds = Dataset::open((dir / "ds").string());
  REQUIRE(ds.episodes().size() == 2);
  const size_t img = gap::testing::pairing_log::kSide * gap::testing::pairing_log::kSide * 3;
  for (size_t e = 0; e < 2; ++e) {
    const auto& ep = ds.episodes()[e];
    const auto& samples = truth[e].samples;
    REQUIRE(ep.length == static_cast<int64_t>(samples.size()));
    for (int64_t k = 0; k < ep.length; ++k) {
      const auto& want = samples[static_cast<size_t>(k)];
      const int64_t i = ep.start + k;
      INFO("episode " << e << " sample " << k << " obs_utime " << want.obs_utime);
      CHECK(ds.utime()[i] == want.obs_utime);
      for (size_t b = 0; b < img; ++b) REQUIRE(static_cast<int>(ds.images(0)[static_cast<size_t>(i) * img + b]) == want.pixel);
      // The state used: position x encodes its utime.
      const double x = 0.3 + 1e-7 * static_cast<double>(want.state_utime % 10'000'000);
      CHECK(ds.state()[i * kStateDim] == static_cast<float>(x));
    }
  }
  fs::remove_all(dir);
}
