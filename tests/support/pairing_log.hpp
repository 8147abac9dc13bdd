#pragma once
// A small LCM log for the observation-pairing rule (docs/dataset-format.md, "Alignment"): the
// observation at tick t is the ARM_STATE with utime t and, per camera, the newest frame with
// utime <= t received before that ARM_STATE. One camera (CAMERA_WRIST, 4 x 4 RGB, every pixel
// the frame's id), ARM_STATE every 10 ms, a policy tick (frame + POLICY_ACTION) every 100 ms.
// At some ticks the frame is logged before the state (lockstep gap-sim), at the others after
// it (a realtime render thread, a camera driver): then the tick pairs the previous frame.
#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace gap::testing::pairing_log {

inline constexpr int kSide = 4;             // frames are kSide x kSide RGB
inline constexpr int kTicks = 6;            // policy ticks per episode
inline constexpr uint8_t kTailPixel = 99;   // the frame of the inexact tail sample

struct Sample {
  int64_t obs_utime;
  uint8_t pixel;      // id of the frame it must pair
  int64_t state_utime;  // utime of the state it must use
};
struct Episode {
  std::vector<Sample> samples;  // what the builder keeps, in order
  int late_ticks = 0;           // ticks whose own frame came after their state
  int dropped_first = 0;        // ticks with no frame received before their state
};

/// Tick k of episode e logs its frame after its state.
inline bool frame_after_state(int e, int k) { return (e + k) % 2 == 1; }

inline int64_t episode_base(int e) { return 1'000'000 + static_cast<int64_t>(e) * 10'000'000; }

/// Writes `episodes` episodes into `path`. `inexact_tail`: each episode also gets a chunk whose
/// obs_utime has no ARM_STATE of its own (between two states), with a frame newer than the
/// state before it that was logged after that state: the builder's fallback (by utime alone).
inline std::vector<Episode> write(const std::string& path, int episodes, bool inexact_tail) {
  lcm::LogFile log(path, "w");
  if (!log.good()) throw std::runtime_error("cannot write " + path);
  int64_t n = 0;
  std::vector<uint8_t> buf;
  auto put = [&](const char* channel, const auto& msg, int64_t stamp) {
    buf.resize(static_cast<size_t>(msg.getEncodedSize()));
    msg.encode(buf.data(), 0, static_cast<int>(buf.size()));
    lcm::LogEvent le;
    le.eventnum = n++;
    le.timestamp = stamp;
    le.channel = channel;
    le.datalen = static_cast<int32_t>(buf.size());
    le.data = buf.data();
    log.writeEvent(&le);
  };
  auto state = [&](int64_t u) {
    gap::arm_state_t s{};
    s.utime = u;
    s.num_joints = 0;
    s.ee_position[0] = 0.3 + 1e-7 * static_cast<double>(u % 10'000'000);
    s.ee_position[2] = 0.3;
    s.ee_orientation[1] = 1.0;  // tool down
    s.gripper = 1.0;
    put("ARM_STATE", s, u);
  };
  auto frame = [&](int64_t u, uint8_t id) {
    gap::image_t img{};
    img.utime = u;
    img.camera = "wrist";
    img.width = kSide;
    img.height = kSide;
    img.row_stride = kSide * 3;
    img.pixel_format = gap::image_t::FORMAT_RGB8;
    img.size = kSide * kSide * 3;
    img.data.assign(static_cast<size_t>(img.size), id);
    put("CAMERA_WRIST", img, u);
  };
  auto chunk = [&](int64_t obs) {
    gap::action_chunk_t a{};
    a.utime = obs;
    a.obs_utime = obs;
    a.source = "expert:pairing";
    a.dt = 0.1;
    a.horizon = 2;
    a.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
    a.position.assign(2, std::vector<double>{0.3, 0.0, 0.3});
    a.orientation.assign(2, std::vector<double>{0.0, 1.0, 0.0, 0.0});
    a.gripper.assign(2, 1.0);
    a.num_joints = 0;
    a.joint_q.assign(2, std::vector<double>());
    put("POLICY_ACTION", a, obs);
  };
  std::vector<Episode> truth;
  for (int e = 0; e < episodes; ++e) {
    const int64_t t0 = episode_base(e);
    gap::episode_t ev{};
    ev.utime = t0 - 5000;
    ev.event = gap::episode_t::EVENT_START;
    ev.episode = e;
    ev.task = "pairing";
    ev.seed = e;
    ev.placement = "id";
    put("EPISODE", ev, ev.utime);
    Episode te;
    int last_pixel = -1;
    for (int j = 0; j < 10 * kTicks; ++j) {
      const int64_t u = t0 + 10'000 * static_cast<int64_t>(j);
      if (j % 10 != 0) {
        state(u);
        if (inexact_tail && j == 10 * kTicks - 5) frame(u + 2000, kTailPixel);  // after its state
        continue;
      }
      const int k = j / 10;
      const auto id = static_cast<uint8_t>(1 + 10 * e + k);
      if (frame_after_state(e, k)) {
        state(u);
        frame(u, id);
        ++te.late_ticks;
        if (last_pixel < 0) ++te.dropped_first;
        else te.samples.push_back({u, static_cast<uint8_t>(last_pixel), u});
      } else {
        frame(u, id);
        state(u);
        te.samples.push_back({u, id, u});
      }
      last_pixel = id;
      chunk(u);
    }
    if (inexact_tail) {
      // Between the states at t0 + 550 ms and 560 ms; the frame of t0 + 552 ms counts.
      const int64_t before = t0 + 10'000 * (10 * kTicks - 5);
      chunk(before + 5000);
      te.samples.push_back({before + 5000, kTailPixel, before});
    }
    ev.utime = t0 + 10'000 * 10 * kTicks + 50'000;
    ev.event = gap::episode_t::EVENT_STOP;
    ev.success = true;
    put("EPISODE", ev, ev.utime);
    truth.push_back(te);
  }
  return truth;
}

}  // namespace gap::testing::pairing_log
