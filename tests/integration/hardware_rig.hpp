#pragma once
// Shared by the hardware-shaped integration tests (test_hardware_loop, test_collection_launch):
// a scratch directory, an LCM URL and emulator paths of the test's own (so a running stack or
// another test cannot collide), the real binaries as children, and an observer that counts
// what a stack publishes.
#include <sys/stat.h>
#include <unistd.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/camera_status_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/image_t.hpp>
#include <gap/servo_status_t.hpp>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"

namespace gap::testing {

inline const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";
inline const std::string kSrc = std::string(GAP_SOURCE_DIR) + "/";

/// A fresh directory under the build tree (kept after the test: the processes' logs are there).
inline std::filesystem::path hw_scratch(const std::string& name) {
  const auto dir = std::filesystem::path(GAP_BINARY_DIR) / "tests" / "hardware_scratch" /
                   (name + "." + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

/// A udpm URL on a port of this test process's own, with the receive buffer images need.
inline std::string hw_url(int salt) {
  return "udpm://239.255.76.67:" + std::to_string(20000 + (::getpid() * 13 + salt * 7) % 20000) +
         "?ttl=0&recv_buf_size=8388608";
}

/// A real binary with stdin from /dev/null and its output in `log`; SIGTERM if the test dies.
inline std::unique_ptr<gap::ChildProcess> hw_spawn(std::vector<std::string> argv, const std::string& log) {
  gap::ChildSpec spec;
  spec.argv = std::move(argv);
  spec.output = log;
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  return std::make_unique<gap::ChildProcess>(spec);
}

inline std::string hw_read(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Waits (event-driven enough: 20 ms polls, generous deadline) until `pred` holds.
inline bool hw_wait(const std::function<bool()>& pred, double seconds) {
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
  while (gap::monotonic_us() < deadline) {
    if (pred()) return true;
    ::usleep(20000);
  }
  return pred();
}

inline bool hw_path_exists(const std::string& path) {
  struct stat st {};
  return ::lstat(path.c_str(), &st) == 0;
}

/// Counts what a stack publishes; `spin()` handles LCM for a while.
struct StackObserver {
  explicit StackObserver(const std::string& url)
      : node(url),
        states(node, gap::channels::kArmState),
        commands(node, gap::channels::kArmCommand),
        wrist(node, gap::channels::kCameraWrist),
        front(node, gap::channels::kCameraFront),
        camera_status(node, gap::channels::kCameraStatus),
        servo(node, gap::channels::kServoStatus),
        chunks(node, gap::channels::kPolicyAction, 100000),
        episodes(node, gap::channels::kEpisode, 1000) {
    states.on_message([this](const gap::arm_state_t& s) {
      ++n_states;
      if (s.fault_flags == 0) ++n_states_ok;
      flags_seen |= s.fault_flags;
    });
    commands.on_message([this](const gap::arm_command_t& c) {
      if (on_command) on_command(c);
    });
    wrist.on_message([this](const gap::image_t&) { ++n_wrist; });
    front.on_message([this](const gap::image_t&) { ++n_front; });
    camera_status.on_message([this](const gap::camera_status_t& s) { status_cameras.insert(s.camera); });
    servo.on_message([this](const gap::servo_status_t& s) {
      ++n_servo;
      if (s.state == gap::servo_status_t::STATE_TRACKING) ++n_servo_tracking;
    });
  }
  /// Handles messages for `ms` milliseconds, moving queued chunks / episodes into the lists.
  void spin(int ms) {
    const int64_t end = gap::monotonic_us() + ms * 1000LL;
    while (gap::monotonic_us() < end) {
      node.handle_for(10);
      drain();
    }
  }
  void drain() {
    gap::action_chunk_t c;
    while (chunks.pop_into(&c)) chunk_list.push_back(c);
    gap::episode_t e;
    while (episodes.pop_into(&e)) episode_list.push_back(e);
  }
  /// Spins until `pred` holds or `seconds` pass.
  bool spin_until(const std::function<bool()>& pred, double seconds) {
    const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
    while (gap::monotonic_us() < deadline) {
      if (pred()) return true;
      spin(20);
    }
    return pred();
  }
  size_t chunks_from(const std::string& prefix) const {
    size_t n = 0;
    for (const auto& c : chunk_list) n += c.source.rfind(prefix, 0) == 0 ? 1 : 0;
    return n;
  }

  gap::LcmNode node;
  gap::LatestSubscription<gap::arm_state_t> states;
  gap::LatestSubscription<gap::arm_command_t> commands;
  gap::LatestSubscription<gap::image_t> wrist, front;
  gap::LatestSubscription<gap::camera_status_t> camera_status;
  gap::LatestSubscription<gap::servo_status_t> servo;
  gap::QueuedSubscription<gap::action_chunk_t> chunks;
  gap::QueuedSubscription<gap::episode_t> episodes;
  std::function<void(const gap::arm_command_t&)> on_command;

  int32_t flags_seen = 0;  ///< OR of every ARM_STATE's fault_flags (reset it to watch a phase)
  int64_t n_states = 0, n_states_ok = 0, n_wrist = 0, n_front = 0, n_servo = 0, n_servo_tracking = 0;
  std::set<std::string> status_cameras;
  std::vector<gap::action_chunk_t> chunk_list;
  std::vector<gap::episode_t> episode_list;
};

}  // namespace gap::testing
