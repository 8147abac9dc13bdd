// Dataset: alignment on synthetic logs with known timestamps, every hostile-log case, and a
// round trip of the format.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>
#include <vector>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer/messages.hpp"
#include "gap/trainer/synthetic_log.hpp"

namespace fs = std::filesystem;
using namespace gap::trainer;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path p = fs::path(GAP_BINARY_DIR) / "tests" / "trainer_scratch" / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

BuildOptions small_images() {
  BuildOptions o;
  o.image_width = 16;
  o.image_height = 12;
  return o;
}

std::vector<uint8_t> read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::vector<uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}
void write_all(const fs::path& p, const std::vector<uint8_t>& b) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

struct EventPos {
  uint64_t offset;
  std::string channel;
  size_t size;
};
std::vector<EventPos> index_log(const fs::path& p) {
  LogReader r(p.string());
  std::vector<EventPos> v;
  LogEvent e;
  while (r.next(&e)) v.push_back({e.offset, std::string(e.channel), e.size});
  return v;
}

}  // namespace

TEST_CASE("alignment to the policy ticks on a synthetic log with known timestamps") {
  const fs::path dir = scratch("align");
  SyntheticLogSpec spec;
  spec.episodes = 2;
  const auto truth = write_synthetic_log((dir / "a.lcmlog").string(), spec);
  const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
  REQUIRE(rep.episodes_kept == 2);
  REQUIRE(rep.skipped.empty());
  CHECK(rep.dropped.count("sample_state_inexact") == 0);
  const Dataset ds = Dataset::open((dir / "ds").string());
  REQUIRE(ds.episodes().size() == 2);
  REQUIRE(ds.horizon() == spec.horizon);
  REQUIRE(ds.cameras().size() == 2);
  const size_t img = 16 * 12 * 3;
  for (size_t e = 0; e < 2; ++e) {
    const auto& ep = ds.episodes()[e];
    const auto& t = truth[e];
    REQUIRE(ep.length == static_cast<int64_t>(t.obs_utime.size()));
    CHECK(ep.task == "synthetic");
    CHECK(ep.seed == 100 + static_cast<int64_t>(e));
    for (int64_t k = 0; k < ep.length; ++k) {
      const int64_t i = ep.start + k;
      const auto kk = static_cast<size_t>(k);
      REQUIRE(ds.utime()[i] == t.obs_utime[kk]);
      // ARM_STATE at obs_utime.
      for (int d = 0; d < 3; ++d) REQUIRE(ds.state()[i * 7 + d] == Approx(t.position[kk][static_cast<size_t>(d)]).margin(1e-6));
      // The latest frame at or before obs_utime, per camera.
      REQUIRE(ds.images(0)[static_cast<size_t>(i) * img] == synthetic_pixel(t.frame_wrist[kk], 0));
      REQUIRE(ds.images(1)[static_cast<size_t>(i) * img + 5] == synthetic_pixel(t.frame_front[kk], 1));
      REQUIRE(ds.expert_phase()[i] == t.phase[kk]);
      // Chunk step j targets the pose of tick k + j + 1.
      for (int j = 0; j < spec.horizon && k + j + 1 < ep.length; ++j)
        for (int d = 0; d < 3; ++d)
          REQUIRE(ds.action()[(i * spec.horizon + j) * kActionDim + d] ==
                  Approx(t.position[kk + static_cast<size_t>(j) + 1][static_cast<size_t>(d)]).margin(1e-6));
      // The current orientation at obs_utime: unit, and what the previous chunk's first
      // step asked for (step 0 of tick k - 1 targets the pose of tick k).
      REQUIRE(ds.ee_quat() != nullptr);
      const float* q = ds.ee_quat() + i * 4;
      REQUIRE(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] == Approx(1.0).margin(1e-5));
      if (k > 0) {
        const float* prev = ds.action() + ((i - 1) * spec.horizon) * kActionDim + 3;
        const float dot = q[0] * prev[0] + q[1] * prev[1] + q[2] * prev[2] + q[3] * prev[3];
        REQUIRE(std::fabs(dot) == Approx(1.0).margin(1e-5));
      }
    }
    // Expert phases switch exactly at the segment starts.
    std::vector<int> switches;
    for (int64_t k = 1; k < ep.length; ++k)
      if (ds.expert_phase()[ep.start + k] != ds.expert_phase()[ep.start + k - 1]) switches.push_back(static_cast<int>(k));
    CHECK(switches == t.switches);
    CHECK_FALSE(ep.phase_names.empty());
  }
  CHECK(rep.samples == static_cast<uint64_t>(ds.num_samples()));
}

TEST_CASE("JPEG frames decode and resize") {
  const fs::path dir = scratch("jpeg");
  SyntheticLogSpec spec;
  spec.episodes = 1;
  spec.jpeg = true;
  const auto truth = write_synthetic_log((dir / "a.lcmlog").string(), spec);
  const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
  REQUIRE(rep.episodes_kept == 1);
  const Dataset ds = Dataset::open((dir / "ds").string());
  const int px = ds.images(0)[16 * 12 * 3 * 3 + 7];
  CHECK(std::abs(px - synthetic_pixel(truth[0].frame_wrist[3], 0)) <= 3);
}

TEST_CASE("hostile logs: every intact episode survives, skips are counted") {
  SECTION("missing EPISODE stop, no frames, unsuccessful, undecodable payloads") {
    const fs::path dir = scratch("hostile1");
    SyntheticLogSpec spec;
    spec.episodes = 6;
    spec.no_stop = {1};
    spec.no_frames = {2};
    spec.failed = {3};
    spec.garbage = {4};
    const auto truth = write_synthetic_log((dir / "a.lcmlog").string(), spec);
    auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    CHECK(rep.episodes_seen == 6);
    CHECK(rep.episodes_kept == 3);  // 0, 4, 5
    CHECK(rep.skipped["missing_stop"] == 1);
    CHECK(rep.skipped["no_frames"] == 1);
    CHECK(rep.skipped["unsuccessful"] == 1);
    CHECK(rep.dropped["undecodable:ARM_STATE"] == 1);
    CHECK(rep.dropped["undecodable:image"] == 1);
    const Dataset ds = Dataset::open((dir / "ds").string());
    REQUIRE(ds.episodes().size() == 3);
    CHECK(ds.episodes()[1].episode == 4);
    // The sample whose latest frame was the undecodable one fell back to the frame before.
    const auto& ep = ds.episodes()[1];
    const size_t i = static_cast<size_t>(ep.start) + 5;
    CHECK(ds.images(0)[i * 16 * 12 * 3] == synthetic_pixel(truth[4].frame_wrist[5], 0));
    // --all keeps the unsuccessful one too.
    BuildOptions all = small_images();
    all.keep_unsuccessful = true;
    rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds_all").string(), all);
    CHECK(rep.episodes_kept == 4);
  }
  SECTION("a discarded episode is never data, not even with --all: EVENT_DISCARD, the old encoding, after the stop") {
    const fs::path dir = scratch("discarded");
    SyntheticLogSpec spec;
    spec.episodes = 5;
    spec.discarded = {1};
    spec.legacy_discarded = {2};  // EVENT_STOP, success false, steps -1: logs from before EVENT_DISCARD
    spec.discarded_after_stop = {3};
    write_synthetic_log((dir / "a.lcmlog").string(), spec);
    BuildOptions all = small_images();
    all.keep_unsuccessful = true;
    auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), all);
    CHECK(rep.episodes_kept == 2);
    CHECK(rep.skipped["discarded"] == 3);
    CHECK(rep.dropped.empty());
    const Dataset ds = Dataset::open((dir / "ds").string());
    REQUIRE(ds.episodes().size() == 2);
    CHECK(ds.episodes()[0].episode == 0);
    CHECK(ds.episodes()[1].episode == 4);
  }
  SECTION("a relabel after the stop is the label the dataset keeps") {
    const fs::path dir = scratch("relabel");
    SyntheticLogSpec spec;
    spec.episodes = 3;
    spec.failed = {1};
    spec.relabelled = {{1, true}, {2, false}};
    write_synthetic_log((dir / "a.lcmlog").string(), spec);
    auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    CHECK(rep.episodes_kept == 2);
    CHECK(rep.episodes_relabelled == 2);
    CHECK(rep.skipped["unsuccessful"] == 1);
    const Dataset ds = Dataset::open((dir / "ds").string());
    REQUIRE(ds.episodes().size() == 2);
    CHECK(ds.episodes()[1].episode == 1);
    CHECK(ds.episodes()[1].success);
    BuildOptions all = small_images();
    all.keep_unsuccessful = true;
    rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds_all").string(), all);
    REQUIRE(rep.episodes_kept == 3);
    const Dataset ds_all = Dataset::open((dir / "ds_all").string());
    CHECK(ds_all.episodes()[0].success);
    CHECK(ds_all.episodes()[1].success);
    CHECK_FALSE(ds_all.episodes()[2].success);  // stopped as a success, relabelled a failure
    CHECK(ds_all.manifest_text().find("\"episodes_relabelled\": 2") != std::string::npos);
  }
  SECTION("duplicate and foreign markers are counted drops and every episode survives") {
    const fs::path dir = scratch("duplicates");
    SyntheticLogSpec spec;
    spec.episodes = 3;
    spec.duplicate_markers = {0, 2};
    spec.foreign_stop = {1};  // another marker's stop inside episode 1
    const auto truth = write_synthetic_log((dir / "a.lcmlog").string(), spec);
    const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    CHECK(rep.episodes_seen == 3);
    CHECK(rep.episodes_kept == 3);
    CHECK(rep.skipped.empty());
    CHECK(rep.dropped.at("episode_duplicate_start") == 2);
    CHECK(rep.dropped.at("episode_duplicate_stop") == 2);
    CHECK(rep.dropped.at("episode_stop_mismatch") == 1);
    const Dataset ds = Dataset::open((dir / "ds").string());
    REQUIRE(ds.episodes().size() == 3);
    for (size_t e = 0; e < 3; ++e) CHECK(ds.episodes()[e].length == static_cast<int64_t>(truth[e].obs_utime.size()));
  }
  SECTION("truncated tail") {
    const fs::path dir = scratch("truncated");
    SyntheticLogSpec spec;
    spec.episodes = 3;
    write_synthetic_log((dir / "a.lcmlog").string(), spec);
    auto bytes = read_all(dir / "a.lcmlog");
    const auto idx = index_log(dir / "a.lcmlog");
    // Cut in the middle of an event in the last episode (2/3 through the file's last third).
    const auto& cut_ev = idx[idx.size() - idx.size() / 6];
    bytes.resize(cut_ev.offset + 20);
    write_all(dir / "a.lcmlog", bytes);
    const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    CHECK(rep.truncated_files == 1);
    CHECK(rep.episodes_kept == 2);
    CHECK(rep.skipped.at("missing_stop") == 1);
  }
  SECTION("corrupted events: the reader resynchronises and loses nothing else") {
    const fs::path dir = scratch("corrupt");
    SyntheticLogSpec spec;
    spec.episodes = 3;
    write_synthetic_log((dir / "a.lcmlog").string(), spec);
    auto bytes = read_all(dir / "a.lcmlog");
    const auto idx = index_log(dir / "a.lcmlog");
    // Three ARM_STATE events inside episode 1: a huge data length, a length that points
    // inside the file, and a damaged sync word; plus random bytes over a fourth.
    std::vector<size_t> victims;
    for (size_t k = idx.size() / 2; k < idx.size() && victims.size() < 4; k += 7)
      if (idx[k].channel == "ARM_STATE") victims.push_back(k);
    REQUIRE(victims.size() == 4);
    auto put32 = [&](uint64_t at, uint32_t v) {
      for (int b = 0; b < 4; ++b) bytes[at + static_cast<uint64_t>(b)] = static_cast<uint8_t>(v >> (24 - 8 * b));
    };
    put32(idx[victims[0]].offset + 24, 0x7ffff000u);
    put32(idx[victims[1]].offset + 24, static_cast<uint32_t>(idx[victims[1]].size + 100));
    bytes[idx[victims[2]].offset + 1] ^= 0x55;
    for (uint64_t b = 0; b < 40; ++b) bytes[idx[victims[3]].offset + 8 + b] = static_cast<uint8_t>(b * 37 + 11);
    write_all(dir / "a.lcmlog", bytes);
    LogReader r((dir / "a.lcmlog").string());
    LogEvent e;
    uint64_t n = 0;
    while (r.next(&e)) ++n;
    CHECK(n == idx.size() - 4);  // exactly the four damaged events are lost
    CHECK(r.stats().corrupt_regions == 4);
    CHECK_FALSE(r.stats().truncated_tail);
    const auto rep = build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    CHECK(rep.episodes_kept == 3);
    CHECK(rep.corrupt_regions == 4);
  }
  SECTION("files that are not logs, missing files, empty files, and a directory") {
    const fs::path dir = scratch("notlogs");
    SyntheticLogSpec spec;
    spec.episodes = 2;
    fs::create_directories(dir / "logs" / "sub");
    write_synthetic_log((dir / "logs" / "sub" / "b.lcmlog").string(), spec);
    { std::ofstream(dir / "logs" / "notes.txt") << "not an LCM log\n"; }
    { std::ofstream(dir / "logs" / "empty.lcmlog"); }
    const auto files = expand_log_paths({(dir / "logs").string(), (dir / "missing.lcmlog").string()});
    REQUIRE(files.size() == 4);
    const auto rep = build_dataset(files, (dir / "ds").string(), small_images());
    CHECK(rep.files == 4);
    CHECK(rep.files_unreadable == 1);
    CHECK(rep.files_not_lcm == 1);
    CHECK(rep.episodes_kept == 2);
  }
  SECTION("no episode at all: NoEpisodeError and no directory") {
    const fs::path dir = scratch("empty");
    { std::ofstream(dir / "x.lcmlog") << "garbage"; }
    CHECK_THROWS_AS(build_dataset({(dir / "x.lcmlog").string()}, (dir / "ds").string(), small_images()), NoEpisodeError);
    CHECK_FALSE(fs::exists(dir / "ds"));
  }
}

TEST_CASE("a recording without EPISODE markers fails naming what is missing and writes nothing") {
  const fs::path dir = scratch("no_markers");
  SyntheticLogSpec spec;
  spec.episodes = 2;
  spec.no_episode_events = true;
  write_synthetic_log((dir / "a.lcmlog").string(), spec);
  try {
    build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images());
    FAIL("no error");
  } catch (const NoEpisodeError& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK(m.find("no EPISODE events") != std::string::npos);
    CHECK(m.find(std::to_string(e.report.arm_states) + " ARM_STATE") != std::string::npos);
    CHECK(e.report.arm_states > 100);
    CHECK(e.report.frames > 10);
    CHECK(e.report.policy_actions > 100);
    CHECK(m.find("gap-teleop") != std::string::npos);
    CHECK(m.find("sim.auto_reset") != std::string::npos);
    CHECK(e.report.dropped.at("outside_episode") == e.report.policy_actions);
  }
  // Nothing under the output's parent but the log: no dataset, no temporary left behind.
  std::vector<std::string> left;
  for (const auto& f : fs::directory_iterator(dir)) left.push_back(f.path().filename().string());
  CHECK(left == std::vector<std::string>{"a.lcmlog"});
}

TEST_CASE("the output directory: a dataset is replaced whole and anything else is refused") {
  const fs::path dir = scratch("replace");
  SyntheticLogSpec spec;
  spec.episodes = 2;
  write_synthetic_log((dir / "a.lcmlog").string(), spec);
  REQUIRE(build_dataset({(dir / "a.lcmlog").string()}, (dir / "ds").string(), small_images()).episodes_kept == 2);
  { std::ofstream(dir / "ds" / "phase_model.bin") << "stale"; }  // gap-train phases' output beside it
  spec.episodes = 1;
  spec.seed = 2;
  write_synthetic_log((dir / "b.lcmlog").string(), spec);
  REQUIRE(build_dataset({(dir / "b.lcmlog").string()}, (dir / "ds").string(), small_images()).episodes_kept == 1);
  CHECK(Dataset::open((dir / "ds").string()).episodes().size() == 1);
  CHECK_FALSE(fs::exists(dir / "ds" / "phase_model.bin"));
  // A failed build leaves the dataset that was there.
  spec.no_episode_events = true;
  write_synthetic_log((dir / "c.lcmlog").string(), spec);
  CHECK_THROWS_AS(build_dataset({(dir / "c.lcmlog").string()}, (dir / "ds").string(), small_images()), NoEpisodeError);
  CHECK(Dataset::open((dir / "ds").string()).episodes().size() == 1);
  // Not a dataset: never replaced.
  fs::create_directories(dir / "notes");
  { std::ofstream(dir / "notes" / "README.txt") << "mine"; }
  CHECK_THROWS_WITH(build_dataset({(dir / "a.lcmlog").string()}, (dir / "notes").string(), small_images()),
                    Catch::Contains("is not a dataset"));
  CHECK(fs::exists(dir / "notes" / "README.txt"));
}

TEST_CASE("dataset format round trip, split, statistics, phase labels, damage detection") {
  const fs::path dir = scratch("roundtrip");
  const int L = 3;
  std::vector<CameraSpec> cams = {{"wrist", "CAMERA_WRIST", 4, 2}};
  std::vector<EpisodeData> eps;
  {
    DatasetWriter w((dir / "ds").string(), cams, L, 0.3, 7);
    for (int e = 0; e < 5; ++e) {
      EpisodeData d;
      const int t = 3 + e;
      d.info.task = e < 3 ? "a" : "b";
      d.info.seed = e;
      d.info.episode = e;
      d.info.success = true;
      d.info.phase_names = {"x", "y"};
      for (int k = 0; k < t; ++k) {
        d.utime.push_back(1000 * e + k);
        d.state.push_back({float(k), float(e), 0.5f, 0, 0, float(k) * 0.1f, 1});
        for (int j = 0; j < L * kActionDim; ++j) d.action.push_back(float(e * 100 + k * 10 + j));
        d.expert_phase.push_back(k / 2);
      }
      d.images.push_back(std::vector<uint8_t>(static_cast<size_t>(t) * 4 * 2 * 3, static_cast<uint8_t>(e + 1)));
      w.add_episode(d);
      eps.push_back(d);
    }
    EpisodeData bad = eps[0];
    bad.state.pop_back();
    CHECK_THROWS_AS(w.add_episode(bad), std::invalid_argument);
    EpisodeData with_quat = eps[0];  // the others have none: all or nothing
    with_quat.ee_quat.assign(with_quat.utime.size(), {1.0f, 0.0f, 0.0f, 0.0f});
    CHECK_THROWS_AS(w.add_episode(with_quat), std::invalid_argument);
    w.finish("{\"note\": 1}");
  }
  const Dataset ds = Dataset::open((dir / "ds").string());
  REQUIRE(ds.episodes().size() == 5);
  REQUIRE(ds.num_samples() == 3 + 4 + 5 + 6 + 7);
  int n_val = 0;
  for (size_t e = 0; e < 5; ++e) {
    const auto& ep = ds.episodes()[e];
    n_val += ep.split == "val";
    CHECK(ep.phase_names == std::vector<std::string>{"x", "y"});
    const auto states = ds.episode_states(e);
    REQUIRE(states.size() == eps[e].state.size());
    for (size_t k = 0; k < states.size(); ++k) {
      CHECK(states[k] == eps[e].state[k]);
      CHECK(ds.utime()[ep.start + static_cast<int64_t>(k)] == eps[e].utime[k]);
      CHECK(ds.expert_phase()[ep.start + static_cast<int64_t>(k)] == eps[e].expert_phase[k]);
      CHECK(ds.action()[(ep.start + static_cast<int64_t>(k)) * L * kActionDim + 5] == eps[e].action[k * L * kActionDim + 5]);
      CHECK(ds.images(0)[static_cast<size_t>(ep.start) * 24 + k * 24] == e + 1);
      CHECK(ds.rho()[ep.start + static_cast<int64_t>(k)] == 0.0f);
    }
  }
  CHECK(n_val >= 1);
  CHECK(n_val < 5);
  CHECK(ds.ee_quat() == nullptr);  // built without orientations
  // Statistics come from the training split only: state[1] is the episode number.
  double sum = 0, n = 0;
  for (const auto& ep : ds.episodes())
    if (ep.split == "train") {
      sum += static_cast<double>(ep.length) * static_cast<double>(ep.episode);
      n += static_cast<double>(ep.length);
    }
  CHECK(ds.state_stats().mean[1] == Approx(sum / n));
  CHECK(ds.delta_stats().mean[0] == Approx(1.0));
  CHECK(ds.delta_stats().std[0] == Approx(1e-6).margin(1e-6));
  // Phase labels.
  std::vector<float> rho(static_cast<size_t>(ds.num_samples()), 0.25f);
  std::vector<uint8_t> cpd(static_cast<size_t>(ds.num_samples()), 0);
  cpd[4] = 1;
  write_phase_labels((dir / "ds").string(), rho, cpd, "{\"alpha\": 1}");
  const Dataset ds2 = Dataset::open((dir / "ds").string());
  CHECK(ds2.rho()[10] == 0.25f);
  CHECK(ds2.cpd()[4] == 1);
  CHECK(ds2.manifest_text().find("\"alpha\"") != std::string::npos);
  CHECK_THROWS(write_phase_labels((dir / "ds").string(), {1.0f}, {0}, ""));
  // Damage is detected, not read past.
  fs::resize_file(dir / "ds" / "state.f32", 12);
  CHECK_THROWS_AS(Dataset::open((dir / "ds").string()), std::runtime_error);
  CHECK_THROWS_AS(Dataset::open((dir / "nothing").string()), std::runtime_error);
}

TEST_CASE("dataset format: the current orientation round-trips, its length is checked") {
  const fs::path dir = scratch("quat");
  {
    DatasetWriter w((dir / "ds").string(), {}, 1, 0.0, 1);
    EpisodeData d;
    d.info.task = "q";
    for (int k = 0; k < 4; ++k) {
      d.utime.push_back(k);
      d.state.push_back({0, 0, 0, 0, 0, 0, 1});
      for (int j = 0; j < kActionDim; ++j) d.action.push_back(0.0f);
      d.expert_phase.push_back(0);
      const float c = std::cos(0.1f * static_cast<float>(k)), s = std::sin(0.1f * static_cast<float>(k));
      d.ee_quat.push_back({c, 0.0f, 0.0f, s});
    }
    EpisodeData short_quat = d;
    short_quat.ee_quat.pop_back();
    CHECK_THROWS_AS(w.add_episode(short_quat), std::invalid_argument);
    w.add_episode(d);
    w.finish("");
  }
  const Dataset ds = Dataset::open((dir / "ds").string());
  REQUIRE(ds.ee_quat() != nullptr);
  CHECK(ds.ee_quat()[3 * 4 + 0] == Approx(std::cos(0.3f)));
  CHECK(ds.ee_quat()[3 * 4 + 3] == Approx(std::sin(0.3f)));
  fs::resize_file(dir / "ds" / "ee_quat.f32", 8);
  CHECK_THROWS_AS(Dataset::open((dir / "ds").string()), std::runtime_error);
}

namespace {
template <class T>
std::vector<uint8_t> encoded(const T& m) {
  std::vector<uint8_t> b(static_cast<size_t>(m.getEncodedSize()));
  REQUIRE(m.encode(b.data(), 0, static_cast<int>(b.size())) == static_cast<int>(b.size()));
  return b;
}
}  // namespace

TEST_CASE("decode_message: the generated decode, hardened: round trips, every truncation, huge counts, flipped bytes") {
  gap::arm_state_t s{};
  s.utime = 123456;
  s.num_joints = 6;
  s.q.assign(6, 0.5);
  s.dq.assign(6, -0.25);
  s.tau.assign(6, 1.0);
  s.ee_orientation[0] = 1.0;
  gap::image_t img{};
  img.utime = 987654321;
  img.camera = "wrist";
  img.width = img.height = 4;
  img.row_stride = 12;
  img.size = 48;
  img.data.assign(48, 7);
  gap::action_chunk_t a{};
  a.utime = 5;
  a.source = "expert";
  a.dt = 0.1;
  a.horizon = 3;
  a.position.assign(3, {0.1, 0.2, 0.3});
  a.orientation.assign(3, {1.0, 0.0, 0.0, 0.0});
  a.gripper.assign(3, 1.0);
  a.num_joints = 2;
  a.joint_q.assign(3, std::vector<double>(2, 0.0));
  const auto bs = encoded(s), bi = encoded(img), ba = encoded(a);

  gap::arm_state_t s2;
  gap::image_t i2;
  gap::action_chunk_t a2;
  REQUIRE(decode_message(bs.data(), bs.size(), &s2));
  CHECK(s2.q == s.q);
  CHECK(s2.utime == s.utime);
  REQUIRE(decode_message(bi.data(), bi.size(), &i2));
  CHECK(i2.data == img.data);
  CHECK(i2.camera == "wrist");
  REQUIRE(decode_message(ba.data(), ba.size(), &a2));
  CHECK(a2.joint_q == a.joint_q);

  // peek_image_utime reads what the generated decode reads, and only from an image_t.
  int64_t t = 0;
  REQUIRE(peek_image_utime(bi.data(), bi.size(), &t));
  CHECK(t == img.utime);
  CHECK_FALSE(peek_image_utime(bs.data(), bs.size(), &t));
  CHECK_FALSE(peek_image_utime(bi.data(), 15, &t));

  // Every truncation is refused, and a wrong type is refused.
  for (size_t n = 0; n < bs.size(); ++n) CHECK_FALSE(decode_message(bs.data(), n, &s2));
  for (size_t n = 0; n < bi.size(); ++n) CHECK_FALSE(decode_message(bi.data(), n, &i2));
  for (size_t n = 0; n < ba.size(); ++n) CHECK_FALSE(decode_message(ba.data(), n, &a2));
  CHECK_FALSE(decode_message(bi.data(), bi.size(), &s2));

  // A count of 2^31 - 1 in a short payload must not allocate it (it would take 16 GB).
  auto huge = bs;
  const size_t count_at = 8 + 24;  // fingerprint, utime, seq, command_seq
  huge[count_at] = 0x7f;
  huge[count_at + 1] = huge[count_at + 2] = huge[count_at + 3] = 0xff;
  CHECK_FALSE(decode_message(huge.data(), huge.size(), &s2));
  auto neg = bs;
  neg[count_at] = 0x80;
  CHECK_FALSE(decode_message(neg.data(), neg.size(), &s2));

  // Random byte flips: never a crash, never an exception (decode_message is noexcept).
  std::mt19937 rng(3);
  for (int k = 0; k < 3000; ++k) {
    auto m = k % 3 == 0 ? bs : k % 3 == 1 ? bi : ba;
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int f = 0; f < flips; ++f) m[rng() % m.size()] = static_cast<uint8_t>(rng());
    if (k % 3 == 0) (void)decode_message(m.data(), m.size(), &s2);
    if (k % 3 == 1) (void)decode_message(m.data(), m.size(), &i2);
    if (k % 3 == 2) (void)decode_message(m.data(), m.size(), &a2);
  }
}
