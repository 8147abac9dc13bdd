#pragma once
// Shared by the teleop tests: recorded input streams, a fake arm over memq:// that follows
// the chunks it receives, and the collected POLICY_ACTION / EPISODE output.
#include <linux/input.h>
#include <unistd.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cstdlib>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/teleop/evdev_device.hpp"

namespace gap::teleop::testing {

/// A fresh file path under the build tree's scratch directory.
inline std::string scratch_path(const std::string& name) {
  const std::string dir = std::string(GAP_BINARY_DIR) + "/tests/teleop_scratch";
  std::system(("mkdir -p " + dir).c_str());
  return dir + "/" + name + "." + std::to_string(::getpid());
}

/// A recorded stream built event by event (times in seconds from the stream's start: a
/// replay's time 0 is its first record, here a SYN_REPORT at 0).
struct Script {
  std::vector<input_event> events{make_input_event(0.0, EV_SYN, SYN_REPORT, 0)};
  Script& key(double t, uint16_t code, int value) { return add(t, EV_KEY, code, value); }
  Script& abs(double t, uint16_t code, int value) { return add(t, EV_ABS, code, value); }
  Script& rel(double t, uint16_t code, int value) { return add(t, EV_REL, code, value); }
  Script& add(double t, uint16_t type, uint16_t code, int value) {
    events.push_back(make_input_event(t, type, code, value));
    events.push_back(make_input_event(t, EV_SYN, SYN_REPORT, 0));
    return *this;
  }
  /// A press and a release 50 ms later.
  Script& tap(double t, uint16_t code) { return key(t, code, 1).key(t + 0.05, code, 0); }
  std::string write(const std::string& name) const {
    const std::string path = scratch_path(name);
    write_input_events(path, events);
    return path;
  }
};

/// Publishes ARM_STATE for a tool that follows the newest chunk exactly (the chunk's straight
/// line through its steps, held at the last one), as an ideal servo would.
class FakeArm {
 public:
  explicit FakeArm(gap::LcmNode& node)
      : pub_(node, gap::channels::kArmState), chunks_(node, gap::channels::kPolicyAction) {
    state_.num_joints = 6;
    state_.q.assign(6, 0.0);
    state_.dq.assign(6, 0.0);
    state_.tau.assign(6, 0.0);
    state_.command_seq = -1;
    position_ = Eigen::Vector3d(0.30, 0.0, 0.35);
    orientation_ = Eigen::Quaterniond(0.0, 1.0, 0.0, 0.0);  // tool down
    state_.gripper = 1.0;
  }
  /// Publishes the state at `utime` after moving along the newest chunk.
  void publish(int64_t utime) {
    if (const gap::action_chunk_t* c = chunks_.latest(); c != nullptr && follow) {
      const double t = static_cast<double>(utime - c->obs_utime) * 1e-6;
      const size_t h = c->position.size();
      const double s = std::clamp(t / c->dt - 1.0, -1.0, static_cast<double>(h - 1));  // step index (fractional)
      const size_t i0 = std::min(h - 1, static_cast<size_t>(std::max(0.0, std::floor(s))));
      const size_t i1 = std::min(h - 1, i0 + 1);
      const double f = s < 0 ? s : s - static_cast<double>(i0);  // before step 0: extrapolate back
      for (int k = 0; k < 3; ++k) {
        const auto kk = static_cast<size_t>(k);
        position_[k] = c->position[i0][kk] + f * (c->position[i1][kk] - c->position[i0][kk]);
      }
      orientation_ = Eigen::Quaterniond(c->orientation[i0][0], c->orientation[i0][1], c->orientation[i0][2],
                                        c->orientation[i0][3]);
      state_.gripper = c->gripper[i0];
    }
    state_.utime = utime;
    for (int k = 0; k < 3; ++k) state_.ee_position[k] = position_[k];
    state_.ee_orientation[0] = orientation_.w();
    state_.ee_orientation[1] = orientation_.x();
    state_.ee_orientation[2] = orientation_.y();
    state_.ee_orientation[3] = orientation_.z();
    pub_.publish(&state_);
  }
  Eigen::Vector3d position() const { return position_; }
  void set_q(size_t joint, double q) { state_.q[joint] = q; }
  bool follow = true;

 private:
  gap::Publisher<gap::arm_state_t> pub_;
  gap::LatestSubscription<gap::action_chunk_t> chunks_;
  gap::arm_state_t state_{};
  Eigen::Vector3d position_;
  Eigen::Quaterniond orientation_;
};

/// Everything teleop published, with the teleop time it was seen at.
struct Recorder {
  explicit Recorder(gap::LcmNode& node)
      : chunks(node, gap::channels::kPolicyAction, 100000), episodes(node, gap::channels::kEpisode, 1000) {}
  void drain(int64_t now_us) {
    gap::action_chunk_t c;
    while (chunks.pop_into(&c)) {
      chunk_list.push_back(c);
      chunk_seen_us.push_back(now_us);
    }
    gap::episode_t e;
    while (episodes.pop_into(&e)) episode_list.push_back(e);
  }
  gap::QueuedSubscription<gap::action_chunk_t> chunks;
  gap::QueuedSubscription<gap::episode_t> episodes;
  std::vector<gap::action_chunk_t> chunk_list;
  std::vector<int64_t> chunk_seen_us;
  std::vector<gap::episode_t> episode_list;
};

/// True if every step of `c` is at the same pose (a stop chunk).
inline bool is_hold(const gap::action_chunk_t& c) {
  for (size_t i = 1; i < c.position.size(); ++i)
    for (size_t k = 0; k < 3; ++k)
      if (std::abs(c.position[i][k] - c.position[0][k]) > 1e-12) return false;
  return true;
}

}  // namespace gap::teleop::testing
