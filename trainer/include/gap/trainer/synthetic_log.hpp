#pragma once
/// @file synthetic_log.hpp
/// Synthetic LCM logs with known ground truth, for tests, benchmarks and demos: episodes of
/// piecewise-straight end-effector motion (known switch ticks, one expert phase per
/// segment), ARM_STATE at a chosen rate, cameras whose pixels encode the frame number,
/// POLICY_ACTION at 10 Hz stamped with an ARM_STATE utime, EPISODE start/stop (discard,
/// relabel), EXPERT_PHASE.

#include <array>
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace gap::trainer {

/// What to write.
struct SyntheticLogSpec {
  int episodes = 3;
  int min_ticks = 60;           ///< policy ticks per episode, drawn in [min_ticks, max_ticks]
  int max_ticks = 80;
  int min_segment_ticks = 12;   ///< straight segments at least this long
  int state_rate_hz = 100;      ///< ARM_STATE rate (1000 on the robot; a divisor of 1e6, multiple of 10)
  int camera_rate_hz = 20;
  int image_width = 32, image_height = 24;
  bool jpeg = false;            ///< JPEG frames instead of rgb8
  int horizon = 9;              ///< chunk length L
  uint32_t seed = 1;
  int64_t start_utime = 1'000'000'000;
  double rotation_speed = 0.3;  ///< [rad/s] peak angular speed in rotating segments
  std::set<int> failed;         ///< episodes that stop with success = false
  std::set<int> discarded;      ///< episodes the operator discarded (EVENT_DISCARD in place of the stop)
  std::set<int> legacy_discarded;  ///< discarded as before EVENT_DISCARD: EVENT_STOP, success false, steps -1
  std::set<int> discarded_after_stop;  ///< a successful stop, then EVENT_DISCARD for it
  std::map<int, bool> relabelled;  ///< after the stop, EVENT_RELABEL with this success label
  std::set<int> duplicate_markers;  ///< START and STOP each written twice (two markers on one bus)
  std::set<int> foreign_stop;   ///< a STOP for another episode number (another marker's) inside the episode
  bool no_episode_events = false;  ///< no EPISODE event at all (a recording without markers)
  std::set<int> no_stop;        ///< episodes whose EPISODE stop is not written
  std::set<int> no_frames;      ///< episodes without any camera frame
  std::set<int> garbage;        ///< episodes with one undecodable ARM_STATE and one bad image
};

/// Ground truth of one written episode.
struct SyntheticEpisode {
  int64_t episode = 0;
  bool success = true;             ///< the final label (after a relabel)
  std::vector<int64_t> obs_utime;  ///< per tick
  std::vector<int> switches;       ///< tick indices where a new segment starts
  /// Per tick, the frame number (pixel value base) of the latest frame at or before
  /// obs_utime per camera (index 0 wrist, 1 front); -1 where none.
  std::vector<int> frame_wrist, frame_front;
  std::vector<std::array<double, 3>> position;  ///< end-effector position per tick
  std::vector<int> phase;                       ///< expert phase index per tick
};

/// Writes the log with lcm::LogFile. @throws std::runtime_error on I/O errors.
std::vector<SyntheticEpisode> write_synthetic_log(const std::string& path, const SyntheticLogSpec& spec);

/// The pixel value that frame number `frame` of camera `camera` (0, 1) is filled with.
inline int synthetic_pixel(int frame, int camera) { return (frame * 7 + camera * 101) % 251; }

}  // namespace gap::trainer
