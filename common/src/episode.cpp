#include "gap/common/episode.hpp"

namespace gap {

gap::episode_t episode_event(const EpisodeResult& r, int8_t event, int64_t utime) {
  gap::episode_t ev{};
  ev.utime = utime;
  ev.event = event;
  ev.episode = r.episode;
  ev.task = r.task;
  ev.seed = r.placement_seed;
  ev.placement = r.placement;
  ev.perturbation = r.perturbation;
  if (event == gap::episode_t::EVENT_STOP) {
    ev.success = r.success;
    ev.duration_s = r.duration_s;
    ev.steps = static_cast<int32_t>(r.steps);
  }
  return ev;
}

}  // namespace gap
