#include "gap/trainer/synthetic_log.hpp"

#include <lcm/lcm-cpp.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/episode_t.hpp>
#include <gap/expert_phase_t.hpp>
#include <gap/image_t.hpp>

#include "gap/common/channels.hpp"

namespace gap::trainer {
namespace {

struct Pending {
  int64_t utime;
  std::string channel;
  std::vector<uint8_t> bytes;
};

template <class T>
Pending encode(int64_t utime, const char* channel, const T& msg) {
  Pending p{utime, channel, std::vector<uint8_t>(static_cast<size_t>(msg.getEncodedSize()))};
  msg.encode(p.bytes.data(), 0, static_cast<int>(p.bytes.size()));
  return p;
}

struct Segment {
  int start_tick;
  Eigen::Vector3d v;      // [m/s]
  Eigen::Vector3d w;      // [rad/s]
  double dg;              // gripper change per second
};

// Continuous pose of an episode at time tau [s] after its first tick.
struct Trajectory {
  std::vector<Segment> seg;
  std::vector<Eigen::Vector3d> p0;
  std::vector<Eigen::Quaterniond> q0;
  std::vector<double> g0;

  void build() {
    Eigen::Vector3d p(0.4, 0.0, 0.3);
    Eigen::Quaterniond q(0, 1, 0, 0);  // tool pointing down
    double g = 1.0;
    for (size_t k = 0; k < seg.size(); ++k) {
      p0.push_back(p);
      q0.push_back(q);
      g0.push_back(g);
      if (k + 1 < seg.size()) {
        const double dt = (seg[k + 1].start_tick - seg[k].start_tick) * 0.1;
        p += seg[k].v * dt;
        q = Eigen::Quaterniond(Eigen::AngleAxisd(seg[k].w.norm() * dt, seg[k].w.normalized())) * q;
        if (seg[k].w.norm() == 0.0) q = q0.back();
        g = std::clamp(g + seg[k].dg * dt, 0.0, 1.0);
      }
    }
  }
  size_t segment_at(double tau) const {
    size_t k = 0;
    while (k + 1 < seg.size() && tau >= seg[k + 1].start_tick * 0.1 - 1e-9) ++k;
    return k;
  }
  void pose(double tau, double p[3], double q[4], double* g) const {
    const size_t k = segment_at(tau);
    const double dt = std::max(0.0, tau - seg[k].start_tick * 0.1);
    const Eigen::Vector3d pp = p0[k] + seg[k].v * dt;
    Eigen::Quaterniond qq = q0[k];
    if (seg[k].w.norm() > 0)
      qq = Eigen::Quaterniond(Eigen::AngleAxisd(seg[k].w.norm() * dt, seg[k].w.normalized())) * q0[k];
    for (int i = 0; i < 3; ++i) p[i] = pp[i];
    q[0] = qq.w();
    q[1] = qq.x();
    q[2] = qq.y();
    q[3] = qq.z();
    *g = std::clamp(g0[k] + seg[k].dg * dt, 0.0, 1.0);
  }
};

gap::image_t make_image(int64_t utime, int64_t seq, const std::string& name, int w, int h, int value, bool jpeg) {
  gap::image_t img;
  img.utime = utime;
  img.seq = seq;
  img.camera = name;
  img.width = w;
  img.height = h;
  cv::Mat m(h, w, CV_8UC3, cv::Scalar(value, value, value));
  if (jpeg) {
    std::vector<uint8_t> buf;
    cv::imencode(".jpg", m, buf, {cv::IMWRITE_JPEG_QUALITY, 95});
    img.pixel_format = gap::image_t::FORMAT_JPEG;
    img.row_stride = 0;
    img.data = buf;
  } else {
    img.pixel_format = gap::image_t::FORMAT_RGB8;
    img.row_stride = w * 3;
    img.data.assign(m.data, m.data + static_cast<size_t>(w) * static_cast<size_t>(h) * 3);
  }
  img.size = static_cast<int32_t>(img.data.size());
  return img;
}

}  // namespace

std::vector<SyntheticEpisode> write_synthetic_log(const std::string& path, const SyntheticLogSpec& spec) {
  if (spec.state_rate_hz < 10 || 1000000 % spec.state_rate_hz != 0 || spec.state_rate_hz % 10 != 0)
    throw std::runtime_error("synthetic log: state_rate_hz must divide 1e6 and be a multiple of 10");
  std::mt19937 rng(spec.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::vector<Pending> ev;
  std::vector<SyntheticEpisode> truth;
  int64_t t = spec.start_utime;
  int64_t frame_no[2] = {0, 0};
  int64_t seq = 0;
  const int64_t state_period = 1000000 / spec.state_rate_hz;
  const int64_t cam_period = 1000000 / std::max(1, spec.camera_rate_hz);
  const int64_t cam_offset[2] = {-2000, -41000};
  const char* cam_channel[2] = {gap::channels::kCameraWrist, gap::channels::kCameraFront};
  const char* cam_name[2] = {"wrist", "front"};

  for (int e = 0; e < spec.episodes; ++e) {
    std::uniform_int_distribution<int> ticks_d(spec.min_ticks, std::max(spec.min_ticks, spec.max_ticks));
    const int ticks = ticks_d(rng);
    Trajectory tr;
    SyntheticEpisode te;
    te.episode = e;
    const bool discard = spec.discarded.count(e) + spec.legacy_discarded.count(e) + spec.discarded_after_stop.count(e) > 0;
    const bool stopped_success = spec.failed.count(e) == 0 && spec.discarded.count(e) + spec.legacy_discarded.count(e) == 0;
    te.success = spec.relabelled.count(e) != 0 ? spec.relabelled.at(e) : stopped_success && !discard;
    for (int k = 0; k < ticks;) {
      Segment s;
      s.start_tick = k;
      Eigen::Vector3d d(gauss(rng), gauss(rng), gauss(rng));
      s.v = d.normalized() * (0.05 + 0.05 * uni(rng));
      s.w = Eigen::Vector3d::Zero();
      if (uni(rng) < 0.5) s.w = Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)).normalized() * spec.rotation_speed;
      s.dg = uni(rng) < 0.3 ? (uni(rng) < 0.5 ? -0.5 : 0.5) : 0.0;
      if (k > 0) te.switches.push_back(k);
      tr.seg.push_back(s);
      std::uniform_int_distribution<int> len(spec.min_segment_ticks, spec.min_segment_ticks * 2);
      k += len(rng);
      if (ticks - k < spec.min_segment_ticks) break;  // the last segment runs to the end
    }
    tr.build();
    const int64_t t0 = t;  // tick 0
    const int64_t t_end = t0 + static_cast<int64_t>(ticks) * 100000;

    gap::episode_t start;
    start.utime = t0 - 5000;
    start.seq = seq++;
    start.event = gap::episode_t::EVENT_START;
    start.episode = e;
    start.task = "synthetic";
    start.seed = 100 + e;
    start.placement = "id";
    const bool markers = !spec.no_episode_events;
    const bool twice = spec.duplicate_markers.count(e) != 0;
    if (markers) ev.push_back(encode(start.utime, gap::channels::kEpisode, start));
    if (markers && twice) ev.push_back(encode(start.utime + 1, gap::channels::kEpisode, start));

    for (int64_t u = t0 - 20 * state_period; u <= t_end + spec.horizon * 100000; u += state_period) {
      gap::arm_state_t s;
      s.utime = u;
      s.seq = seq++;
      s.command_seq = -1;
      s.num_joints = 0;
      s.fault_flags = 0;
      tr.pose(std::max(0.0, static_cast<double>(u - t0) * 1e-6), s.ee_position, s.ee_orientation, &s.gripper);
      ev.push_back(encode(u, gap::channels::kArmState, s));
    }
    std::vector<std::vector<int64_t>> frame_times(2);
    std::vector<std::vector<int>> frame_ids(2);
    if (spec.no_frames.count(e) == 0) {
      for (int c = 0; c < 2; ++c) {
        for (int64_t u = t0 + cam_offset[c]; u <= t_end; u += cam_period) {
          const int id = static_cast<int>(frame_no[c]++);
          frame_times[static_cast<size_t>(c)].push_back(u);
          frame_ids[static_cast<size_t>(c)].push_back(id);
          const auto img = make_image(u, id, cam_name[c], spec.image_width, spec.image_height,
                                      synthetic_pixel(id, c), spec.jpeg);
          ev.push_back(encode(u, cam_channel[c], img));
        }
      }
    }
    for (int k = 0; k < ticks; ++k) {
      const int64_t obs = t0 + static_cast<int64_t>(k) * 100000;
      te.obs_utime.push_back(obs);
      {
        double p[3], q[4], g;
        tr.pose(k * 0.1, p, q, &g);
        te.position.push_back({p[0], p[1], p[2]});
        te.phase.push_back(static_cast<int>(tr.segment_at(k * 0.1)));
      }
      for (int c = 0; c < 2; ++c) {
        const auto& ft = frame_times[static_cast<size_t>(c)];
        const auto it = std::upper_bound(ft.begin(), ft.end(), obs);
        const int id = it == ft.begin() ? -1 : frame_ids[static_cast<size_t>(c)][static_cast<size_t>(it - ft.begin() - 1)];
        (c == 0 ? te.frame_wrist : te.frame_front).push_back(id);
      }
      gap::action_chunk_t a;
      a.utime = obs + 500;
      a.seq = seq++;
      a.obs_utime = obs;
      a.session = 42;
      a.source = "expert:synthetic";
      a.dt = 0.1;
      a.horizon = spec.horizon;
      a.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
      a.position.resize(static_cast<size_t>(spec.horizon));
      a.orientation.resize(static_cast<size_t>(spec.horizon));
      a.gripper.resize(static_cast<size_t>(spec.horizon));
      a.num_joints = 0;
      a.joint_q.resize(static_cast<size_t>(spec.horizon));
      for (int j = 0; j < spec.horizon; ++j) {
        double p[3], q[4], g;
        tr.pose((k + j + 1) * 0.1, p, q, &g);
        a.position[static_cast<size_t>(j)].assign(p, p + 3);
        a.orientation[static_cast<size_t>(j)].assign(q, q + 4);
        a.gripper[static_cast<size_t>(j)] = g;
      }
      ev.push_back(encode(a.utime, gap::channels::kPolicyAction, a));
      gap::expert_phase_t ph;
      ph.utime = obs;
      ph.seq = seq++;
      ph.task = "synthetic";
      ph.phase_index = static_cast<int32_t>(tr.segment_at(k * 0.1));
      ph.phase_name = "segment" + std::to_string(ph.phase_index);
      ev.push_back(encode(obs, gap::channels::kExpertPhase, ph));
    }
    if (spec.garbage.count(e) != 0 && ticks > 6) {
      const int64_t u = t0 + 5 * 100000 - 1000;
      Pending bad{u, gap::channels::kArmState, std::vector<uint8_t>(64)};
      for (auto& b : bad.bytes) b = static_cast<uint8_t>(rng());
      ev.push_back(bad);
      // A frame that peeks fine (hash, utime) but cannot be decoded: the sample falls back.
      auto img = encode(u, gap::channels::kCameraWrist,
                        make_image(u, 0, "wrist", spec.image_width, spec.image_height, 0, false));
      img.bytes.resize(img.bytes.size() / 2);
      ev.push_back(img);
    }
    if (markers && spec.foreign_stop.count(e) != 0) {
      gap::episode_t other = start;
      other.utime = t0 + (t_end - t0) / 2;
      other.seq = seq++;
      other.event = gap::episode_t::EVENT_STOP;
      other.episode = 1000 + e;
      ev.push_back(encode(other.utime, gap::channels::kEpisode, other));
    }
    if (markers && spec.no_stop.count(e) == 0) {
      gap::episode_t stop = start;
      stop.utime = t_end + 50000;
      stop.seq = seq++;
      stop.event = spec.discarded.count(e) != 0 ? gap::episode_t::EVENT_DISCARD : gap::episode_t::EVENT_STOP;
      stop.success = stopped_success;
      stop.duration_s = ticks * 0.1;
      stop.steps = spec.legacy_discarded.count(e) > 0 ? -1 : ticks;  // gap-teleop's discard before EVENT_DISCARD
      ev.push_back(encode(stop.utime, gap::channels::kEpisode, stop));
      if (twice) ev.push_back(encode(stop.utime + 1, gap::channels::kEpisode, stop));
      gap::episode_t after = stop;  // the operator's verdict after the stop
      after.steps = 0;
      after.duration_s = 0;
      if (spec.discarded_after_stop.count(e) != 0) {
        after.utime = stop.utime + 200000;
        after.seq = seq++;
        after.event = gap::episode_t::EVENT_DISCARD;
        ev.push_back(encode(after.utime, gap::channels::kEpisode, after));
      }
      if (spec.relabelled.count(e) != 0) {
        after.utime = stop.utime + 300000;
        after.seq = seq++;
        after.event = gap::episode_t::EVENT_RELABEL;
        after.success = spec.relabelled.at(e);
        ev.push_back(encode(after.utime, gap::channels::kEpisode, after));
      }
    }
    truth.push_back(te);
    t = t_end + spec.horizon * 100000 + 1000000;
  }
  std::stable_sort(ev.begin(), ev.end(), [](const Pending& a, const Pending& b) { return a.utime < b.utime; });
  lcm::LogFile log(path, "w");
  if (!log.good()) throw std::runtime_error("synthetic log: cannot write " + path);
  int64_t n = 0;
  for (auto& p : ev) {
    lcm::LogEvent le;
    le.eventnum = n++;
    le.timestamp = p.utime;
    le.channel = p.channel;
    le.datalen = static_cast<int32_t>(p.bytes.size());
    le.data = p.bytes.data();
    if (log.writeEvent(&le) != 0) throw std::runtime_error("synthetic log: write failed: " + path);
  }
  return truth;
}

}  // namespace gap::trainer
