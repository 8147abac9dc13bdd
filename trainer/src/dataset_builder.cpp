// gap-train dataset: logs -> episodes -> aligned samples -> dataset (see dataset_builder.hpp).
#include "gap/trainer/dataset_builder.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <unistd.h>

#include "gap/common/channels.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer/messages.hpp"
#include "gap/trainer/proprio.hpp"

namespace gap::trainer {
namespace fs = std::filesystem;

namespace {

// `order`: the event's position in the logs read so far (BuildReport::events when it was
// read), i.e. the order in which a subscriber on the recorded bus received it.
struct Frame {
  int64_t utime;
  const uint8_t* data;  // into the log's mapping, decoded only when a sample uses it
  size_t size;
  uint64_t order;
};

struct StateRec {
  int64_t utime;
  double p[3], q[4], g;
  uint64_t order;
};

struct ActionRec {
  int64_t obs_utime;
  gap::action_chunk_t msg;
};

struct PhaseRec {
  int64_t utime;
  int32_t index;
};

struct OpenEpisode {
  gap::episode_t start;
  gap::episode_t stop;  // once closed: its EVENT_STOP (success relabelled in place)
  std::vector<StateRec> states;
  std::vector<std::vector<Frame>> frames;  // per configured camera
  std::vector<ActionRec> actions;  // POLICY_ACTION: what drove the arm
  std::vector<ActionRec> labels;   // EXPERT_ACTION: the clean expert chunks, when collected with noise
  std::vector<PhaseRec> phases;
  std::vector<std::string> phase_names;
};

bool finite_all(const double* v, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

// Decodes one image_t payload into RGB at w x h; false when it cannot.
bool decode_frame(const Frame& f, int w, int h, uint8_t* out) {
  gap::image_t img;
  if (!decode_message(f.data, f.size, &img)) return false;
  if (img.width < 1 || img.height < 1 || img.width > 16384 || img.height > 16384) return false;
  cv::Mat rgb;
  try {
    const auto width = static_cast<size_t>(img.width), height = static_cast<size_t>(img.height);
    if (img.pixel_format == gap::image_t::FORMAT_RGB8 || img.pixel_format == gap::image_t::FORMAT_BGR8 ||
        img.pixel_format == gap::image_t::FORMAT_MONO8) {
      const size_t ch = img.pixel_format == gap::image_t::FORMAT_MONO8 ? 1 : 3;
      const size_t stride = img.row_stride > 0 ? static_cast<size_t>(img.row_stride) : width * ch;
      if (stride < width * ch || img.data.size() < stride * (height - 1) + width * ch) return false;
      const cv::Mat view(img.height, img.width, ch == 1 ? CV_8UC1 : CV_8UC3, img.data.data(), stride);
      if (ch == 1) cv::cvtColor(view, rgb, cv::COLOR_GRAY2RGB);
      else if (img.pixel_format == gap::image_t::FORMAT_BGR8) cv::cvtColor(view, rgb, cv::COLOR_BGR2RGB);
      else rgb = view;
    } else if (img.pixel_format == gap::image_t::FORMAT_JPEG || img.pixel_format == gap::image_t::FORMAT_PNG) {
      const cv::Mat buf(1, static_cast<int>(img.data.size()), CV_8UC1, img.data.data());
      const cv::Mat bgr = cv::imdecode(buf, cv::IMREAD_COLOR);
      if (bgr.empty()) return false;
      cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    } else {
      return false;
    }
    cv::Mat dst(h, w, CV_8UC3, out);
    if (rgb.cols == w && rgb.rows == h) rgb.copyTo(dst);
    else cv::resize(rgb, dst, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    return dst.data == out;  // resize must not have reallocated
  } catch (const cv::Exception&) {
    return false;
  }
}

class Builder {
 public:
  Builder(const std::string& out, const BuildOptions& o) : out_(out), opt_(o) {
    if (opt_.image_width < 1 || opt_.image_height < 1) throw std::runtime_error("dataset: bad image size");
    for (const auto& c : opt_.cameras) {
      CameraSpec s;
      s.name = c.first;
      s.channel = c.second;
      s.width = opt_.image_width;
      s.height = opt_.image_height;
      specs_.push_back(s);
      report.cameras.push_back(c.first);
    }
    horizon_ = opt_.horizon;
    before_frame_.assign(specs_.size(), Frame{0, nullptr, 0, 0});
  }

  void file(const std::string& path, uint64_t done_before, uint64_t total, const ProgressFn& progress) {
    ++report.files;
    std::optional<LogReader> reader;
    try {
      reader.emplace(path);
    } catch (const std::exception&) {
      ++report.files_unreadable;
      return;
    }
    report.bytes += reader->size();
    LogEvent ev;
    uint64_t last_report = 0;
    const uint64_t events_before = report.events;
    while (reader->next(&ev)) {
      ++report.events;
      handle(ev);
      if (progress && reader->position() - last_report >= (4u << 20)) {
        last_report = reader->position();
        progress(done_before + reader->position(), total, report.events);
      }
    }
    // A relabel or discard after the stop can only come before the next start, within
    // this file: the stopped episode's frames point into its mapping.
    finish_stopped();
    if (open_) skip_open("missing_stop");
    before_frame_.assign(specs_.size(), Frame{0, nullptr, 0, 0});  // they point into this file
    before_state_.reset();
    const auto& st = reader->stats();
    // A damaged head is resynchronised; a file with no valid event at all is not a log
    // (then its bytes are not "corruption" or a "truncated tail").
    if (report.events == events_before && reader->size() > 0) {
      ++report.files_not_lcm;
    } else {
      report.corrupt_regions += st.corrupt_regions;
      report.bytes_skipped += st.bytes_skipped;
      if (st.truncated_tail) ++report.truncated_files;
    }
    if (progress) progress(done_before + reader->size(), total, report.events);
  }

  void set_source(const std::string& s) { source_ = s; }

  /// Writes the manifest; false (nothing written) when no episode was kept.
  bool finish() {
    if (!writer_) return false;
    writer_->finish(report.to_json());
    writer_.reset();
    return true;
  }

  BuildReport report;

 private:
  void drop(const char* reason, uint64_t n = 1) { report.dropped[reason] += n; }

  void skip_open(const char* reason) {
    ++report.skipped[reason];
    open_.reset();
  }

  // EPISODE events (docs/dataset-format.md, "Episodes"): START opens; STOP closes the open
  // episode and holds it back until the next START or the end of the file, so that a
  // RELABEL or DISCARD after its stop (gap-teleop) still counts; DISCARD (or, in logs from
  // before EVENT_DISCARD, STOP with success false and steps < 0) ends it as no data.
  // Duplicates and markers for another episode (two markers on one bus) are counted drops.
  void on_episode(const gap::episode_t& e) {
    const bool legacy_discard = e.event == gap::episode_t::EVENT_STOP && !e.success && e.steps < 0;
    if (e.event == gap::episode_t::EVENT_START) {
      if (open_ && same_episode(open_->start, e)) return drop("episode_duplicate_start");
      finish_stopped();
      if (open_) skip_open("missing_stop");
      open(e);
    } else if (e.event == gap::episode_t::EVENT_STOP || e.event == gap::episode_t::EVENT_DISCARD) {
      const bool discard = legacy_discard || e.event == gap::episode_t::EVENT_DISCARD;
      if (open_ && e.episode == open_->start.episode) {
        finish_stopped();
        std::unique_ptr<OpenEpisode> ep = std::move(open_);
        last_stopped_ = e.episode;
        if (discard) return void(++report.skipped["discarded"]);
        ep->stop = e;
        stopped_ = std::move(ep);
      } else if (open_) {
        drop("episode_stop_mismatch");  // not the open episode's: another marker's
      } else if (discard && stopped_ && e.episode == stopped_->start.episode) {
        stopped_.reset();  // thrown away after its stop
        ++report.skipped["discarded"];
      } else if (last_stopped_ && e.episode == *last_stopped_) {
        drop("episode_duplicate_stop");
      } else {
        drop("stop_without_start");
      }
    } else if (e.event == gap::episode_t::EVENT_RELABEL) {
      if (!stopped_ || e.episode != stopped_->start.episode) return drop("relabel_unmatched");
      if (stopped_->stop.success != e.success) ++report.episodes_relabelled;
      stopped_->stop.success = e.success;
    } else {
      drop("episode_bad_event");
    }
  }

  static bool same_episode(const gap::episode_t& a, const gap::episode_t& b) {
    return a.episode == b.episode && a.task == b.task && a.seed == b.seed && a.placement == b.placement;
  }

  void finish_stopped() {
    if (!stopped_) return;
    std::unique_ptr<OpenEpisode> ep = std::move(stopped_);
    close_episode(std::move(ep));
  }

  void open(const gap::episode_t& e) {
    ++report.episodes_seen;
    open_ = std::make_unique<OpenEpisode>();
    open_->start = e;
    open_->frames.resize(specs_.size());
    // The newest frame / state from just before the start (at most 1 s old) belong to
    // the first tick; they are used up here so that no later episode sees them.
    constexpr int64_t kMaxAgeUs = 1'000'000;
    for (size_t c = 0; c < specs_.size(); ++c)
      if (before_frame_[c].data != nullptr && before_frame_[c].utime >= e.utime - kMaxAgeUs)
        open_->frames[c].push_back(before_frame_[c]);
    if (before_state_ && before_state_->utime >= e.utime - kMaxAgeUs) open_->states.push_back(*before_state_);
    before_frame_.assign(specs_.size(), Frame{0, nullptr, 0, 0});
    before_state_.reset();
  }

  void handle(const LogEvent& ev) {
    const std::string_view ch = ev.channel;
    if (ch == gap::channels::kEpisode) {
      ++report.episode_events;
      gap::episode_t e;
      if (!decode_message(ev.data, ev.size, &e)) return drop("undecodable:EPISODE");
      return on_episode(e);
    }
    if (ch == gap::channels::kArmState) {
      ++report.arm_states;
      gap::arm_state_t s;
      if (!decode_message(ev.data, ev.size, &s)) return drop("undecodable:ARM_STATE");
      if (!ProprioTracker::valid_pose(s.ee_position, s.ee_orientation, s.gripper)) return drop("arm_state_invalid");
      StateRec r{s.utime, {}, {}, s.gripper, report.events};
      std::memcpy(r.p, s.ee_position, sizeof(r.p));
      std::memcpy(r.q, s.ee_orientation, sizeof(r.q));
      if (open_) open_->states.push_back(r);
      else before_state_ = r;
      return;
    }
    const int cam = camera_index(ch);
    if (cam >= 0) {
      ++report.frames;
      int64_t utime = 0;
      if (!peek_image_utime(ev.data, ev.size, &utime)) return drop("undecodable:image");
      const Frame f{utime, ev.data, ev.size, report.events};
      if (open_) open_->frames[static_cast<size_t>(cam)].push_back(f);
      else before_frame_[static_cast<size_t>(cam)] = f;
      return;
    }
    if (ch == gap::channels::kPolicyAction) ++report.policy_actions;
    if (!open_) {
      if (ch == gap::channels::kPolicyAction) drop("outside_episode");
      return;
    }
    if (ch == gap::channels::kPolicyAction || ch == gap::channels::kExpertAction) {
      const bool label = ch == gap::channels::kExpertAction;
      ActionRec a;
      if (!decode_message(ev.data, ev.size, &a.msg))
        return drop(label ? "undecodable:EXPERT_ACTION" : "undecodable:POLICY_ACTION");
      if (!opt_.source_prefix.empty() && a.msg.source.rfind(opt_.source_prefix, 0) != 0) return drop("action_other_source");
      a.obs_utime = a.msg.obs_utime;
      (label ? open_->labels : open_->actions).push_back(std::move(a));
    } else if (ch == gap::channels::kExpertPhase) {
      gap::expert_phase_t p;
      if (!decode_message(ev.data, ev.size, &p)) return drop("undecodable:EXPERT_PHASE");
      if (p.phase_index < 0 || p.phase_index > 1000) return drop("expert_phase_invalid");
      open_->phases.push_back({p.utime, p.phase_index});
      auto& names = open_->phase_names;
      if (names.size() <= static_cast<size_t>(p.phase_index)) names.resize(static_cast<size_t>(p.phase_index) + 1);
      names[static_cast<size_t>(p.phase_index)] = p.phase_name;
    }
  }

  int camera_index(std::string_view ch) const {
    for (size_t c = 0; c < specs_.size(); ++c)
      if (ch == specs_[c].channel) return static_cast<int>(c);
    return -1;
  }

  void make_writer(int horizon) {
    horizon_ = horizon;
    writer_ = std::make_unique<DatasetWriter>(out_, specs_, horizon, opt_.val_fraction, opt_.split_seed);
  }

  // A stopped episode, its label final: checked, aligned and written (or skipped, counted).
  void close_episode(std::unique_ptr<OpenEpisode> ep) {
    const gap::episode_t& stop = ep->stop;
    if (!stop.success && !opt_.keep_unsuccessful) return void(++report.skipped["unsuccessful"]);
    // An episode collected with execution noise carries the clean expert's chunks on
    // EXPERT_ACTION: those are the labels (DART); the executed POLICY_ACTION chunks are not.
    if (!ep->labels.empty()) {
      ep->actions = std::move(ep->labels);
      ++report.episodes_with_expert_labels;
    }
    if (ep->actions.empty()) return void(++report.skipped["no_actions"]);
    if (ep->states.empty()) return void(++report.skipped["no_states"]);
    for (const auto& f : ep->frames)
      if (f.empty()) return void(++report.skipped["no_frames"]);

    auto by_utime = [](const auto& a, const auto& b) { return a.utime < b.utime; };
    std::stable_sort(ep->states.begin(), ep->states.end(), by_utime);
    for (auto& f : ep->frames) std::stable_sort(f.begin(), f.end(), by_utime);
    std::stable_sort(ep->phases.begin(), ep->phases.end(), by_utime);
    std::stable_sort(ep->actions.begin(), ep->actions.end(),
                     [](const ActionRec& a, const ActionRec& b) { return a.obs_utime < b.obs_utime; });

    EpisodeData out;
    out.images.resize(specs_.size());
    const size_t img_bytes = static_cast<size_t>(opt_.image_width) * static_cast<size_t>(opt_.image_height) * 3;
    ProprioTracker tracker;
    int64_t last_obs = INT64_MIN;
    std::vector<uint8_t> pixels(img_bytes);
    for (const ActionRec& a : ep->actions) {
      const auto& m = a.msg;
      if (a.obs_utime <= last_obs) {
        drop("action_duplicate_obs_utime");
        continue;
      }
      if (m.kind != gap::action_chunk_t::KIND_EE_ABSOLUTE) {
        drop("action_not_ee_absolute");
        continue;
      }
      if (m.horizon < 1 || !finite_all(&m.gripper[0], m.gripper.size())) {
        drop("action_invalid");
        continue;
      }
      bool finite = true;
      for (int j = 0; j < m.horizon; ++j)
        finite = finite && finite_all(m.position[static_cast<size_t>(j)].data(), 3) &&
                 finite_all(m.orientation[static_cast<size_t>(j)].data(), 4);
      if (!finite) {
        drop("action_invalid");
        continue;
      }
      if (horizon_ == 0 && !writer_) horizon_ = m.horizon;
      if (m.horizon != horizon_) {
        drop("action_horizon_mismatch");
        continue;
      }
      // The observation of policy tick obs_utime as gap-infer forms it when that ARM_STATE
      // arrives: the ARM_STATE with utime == obs_utime (the first received) and, per camera,
      // the newest frame with utime <= obs_utime received before it (log order). Without an
      // exact state: the newest state before obs_utime (counted) and frames by utime alone.
      auto it = std::lower_bound(ep->states.begin(), ep->states.end(), a.obs_utime,
                                 [](const StateRec& s, int64_t t) { return s.utime < t; });
      const bool exact = it != ep->states.end() && it->utime == a.obs_utime;
      if (!exact && it == ep->states.begin()) {
        drop("sample_no_state_yet");
        continue;
      }
      const StateRec& s = exact ? *it : *(it - 1);
      if (!exact) drop("sample_state_inexact");
      const uint64_t received_before = exact ? s.order : UINT64_MAX;
      bool ok = true;
      for (size_t c = 0; c < specs_.size() && ok; ++c) {
        const auto& fr = ep->frames[c];
        auto fit = std::upper_bound(fr.begin(), fr.end(), a.obs_utime,
                                    [](int64_t t, const Frame& f) { return t < f.utime; });
        // Newest first; frames that arrived after the state are no candidates (counted once
        // per sample and camera when one was newer than the frame used), and an undecodable
        // candidate falls back to the one before it (up to 3).
        bool decoded = false, late = false;
        int candidates = 0;
        while (fit != fr.begin() && candidates < 4) {
          --fit;
          if (fit->order > received_before) {
            late = true;
            continue;
          }
          ++candidates;
          if (decode_frame(*fit, opt_.image_width, opt_.image_height, pixels.data())) {
            decoded = true;
            break;
          }
          drop("undecodable:image");
        }
        if (late) drop("sample_frame_received_after_state");
        if (candidates == 0) {
          drop("sample_no_frame_yet");
          ok = false;
          break;
        }
        if (!decoded) {
          ok = false;
          break;
        }
        out.images[c].insert(out.images[c].end(), pixels.begin(), pixels.end());
      }
      if (!ok) {
        for (size_t c = 0; c < specs_.size(); ++c)
          if (out.images[c].size() > out.utime.size() * img_bytes) out.images[c].resize(out.utime.size() * img_bytes);
        continue;
      }
      last_obs = a.obs_utime;
      out.utime.push_back(a.obs_utime);
      out.state.push_back(tracker.update(s.p, s.q, s.g));
      const Eigen::Vector4d qs(s.q[0], s.q[1], s.q[2], s.q[3]);
      const Eigen::Vector4d qn = qs.normalized();  // valid_pose: finite, near unit length
      out.ee_quat.push_back({static_cast<float>(qn[0]), static_cast<float>(qn[1]), static_cast<float>(qn[2]),
                             static_cast<float>(qn[3])});
      for (int j = 0; j < m.horizon; ++j) {
        const auto& p = m.position[static_cast<size_t>(j)];
        const auto& q = m.orientation[static_cast<size_t>(j)];
        // Same quaternion hemisphere as the current orientation: q and -q are one rotation.
        const double sign = Eigen::Vector4d(q[0], q[1], q[2], q[3]).dot(qs) < 0 ? -1.0 : 1.0;
        const float v[kActionDim] = {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]),
                                     static_cast<float>(sign * q[0]), static_cast<float>(sign * q[1]),
                                     static_cast<float>(sign * q[2]), static_cast<float>(sign * q[3]),
                                     static_cast<float>(m.gripper[static_cast<size_t>(j)])};
        out.action.insert(out.action.end(), v, v + kActionDim);
      }
      auto pit = std::upper_bound(ep->phases.begin(), ep->phases.end(), a.obs_utime,
                                  [](int64_t t, const PhaseRec& p) { return t < p.utime; });
      out.expert_phase.push_back(pit == ep->phases.begin() ? -1 : (pit - 1)->index);
    }
    if (out.utime.empty()) return void(++report.skipped["no_samples"]);

    const auto& st = ep->start;
    out.info.task = st.task;
    out.info.seed = st.seed;
    out.info.episode = st.episode;
    out.info.success = stop.success;
    out.info.placement = st.placement;
    out.info.perturbation = st.perturbation;
    out.info.source = source_;
    out.info.phase_names = ep->phase_names;
    if (!writer_) make_writer(horizon_);
    writer_->add_episode(out);
    ++report.episodes_kept;
    report.samples += out.utime.size();
    report.duration_s += static_cast<double>(out.utime.back() - out.utime.front()) * 1e-6;
  }

  std::string out_;
  BuildOptions opt_;
  std::vector<CameraSpec> specs_;
  int horizon_ = 0;
  std::unique_ptr<DatasetWriter> writer_;
  std::unique_ptr<OpenEpisode> open_;
  std::unique_ptr<OpenEpisode> stopped_;  // stopped, not yet written: a relabel / discard may follow
  std::optional<int64_t> last_stopped_;   // episode number of the last STOP / DISCARD that closed one
  std::vector<Frame> before_frame_;       // newest frame per camera outside any episode
  std::optional<StateRec> before_state_;  // newest state outside any episode
  std::string source_;
};

}  // namespace

std::string BuildReport::to_json() const {
  nlohmann::json j = {{"files", files},
                      {"files_unreadable", files_unreadable},
                      {"files_not_lcm", files_not_lcm},
                      {"bytes", bytes},
                      {"events", events},
                      {"corrupt_regions", corrupt_regions},
                      {"bytes_skipped", bytes_skipped},
                      {"truncated_files", truncated_files},
                      {"episode_events", episode_events},
                      {"arm_states", arm_states},
                      {"frames", frames},
                      {"policy_actions", policy_actions},
                      {"episodes_seen", episodes_seen},
                      {"episodes_relabelled", episodes_relabelled},
                      {"episodes_kept", episodes_kept},
                      {"episodes_with_expert_labels", episodes_with_expert_labels},
                      {"samples", samples},
                      {"duration_s", duration_s},
                      {"skipped", skipped},
                      {"dropped", dropped},
                      {"cameras", cameras}};
  return j.dump();
}

std::string BuildReport::to_text() const {
  std::ostringstream o;
  o << "files: " << files << " (" << files_unreadable << " unreadable, " << files_not_lcm << " not LCM logs, "
    << truncated_files << " with a truncated tail), " << bytes / 1e6 << " MB, " << events << " events, "
    << corrupt_regions << " corrupt regions (" << bytes_skipped << " bytes skipped)\n";
  o << "events: " << episode_events << " EPISODE, " << arm_states << " ARM_STATE, " << frames << " camera frames, "
    << policy_actions << " POLICY_ACTION\n";
  o << "episodes: " << episodes_seen << " seen, " << episodes_kept << " kept";
  for (const auto& [k, v] : skipped) o << ", " << v << " skipped (" << k << ")";
  if (episodes_relabelled > 0) o << ", " << episodes_relabelled << " relabelled";
  o << "\nsamples: " << samples << ", duration " << duration_s << " s, cameras:";
  for (const auto& c : cameras) o << " " << c;
  if (!dropped.empty()) {
    o << "\ndropped:";
    for (const auto& [k, v] : dropped) o << " " << k << "=" << v;
  }
  o << "\n";
  return o.str();
}

std::vector<std::string> expand_log_paths(const std::vector<std::string>& paths) {
  std::vector<std::string> out;
  for (const auto& p : paths) {
    std::error_code ec;
    if (fs::is_directory(p, ec)) {
      std::vector<std::string> found;
      for (auto it = fs::recursive_directory_iterator(p, fs::directory_options::skip_permission_denied, ec);
           !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
        if (it->is_regular_file(ec)) found.push_back(it->path().string());
      std::sort(found.begin(), found.end());
      out.insert(out.end(), found.begin(), found.end());
    } else {
      out.push_back(p);  // a missing file is reported by the build as unreadable
    }
  }
  return out;
}

namespace {

// Whether `dir` may be replaced by a new dataset: a dataset (gap-train adds files such as
// phase_model.bin beside the manifest), an empty directory, or an unfinished build (array
// files only, no manifest).
bool replaceable(const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return true;
  if (!fs::is_directory(dir, ec)) return false;
  if (fs::exists(dir / "manifest.json", ec)) return true;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string x = e.path().extension().string();
    if (!e.is_regular_file(ec) || (x != ".i64" && x != ".f32" && x != ".i32" && x != ".u8" && x != ".tmp")) return false;
  }
  return !ec;
}

std::string no_episode_message(const BuildReport& r, const BuildOptions& o) {
  std::ostringstream m;
  if (r.episode_events == 0) {
    m << "no EPISODE events in the logs (they hold " << r.arm_states << " ARM_STATE, " << r.frames
      << " camera frames, " << r.policy_actions << " POLICY_ACTION), so nothing says where an episode starts "
      << "and stops. Record the markers with the data: gap-teleop marks episodes (b begins, y / n stop, u "
      << "discards), gap-sim marks each auto-reset episode (sim.auto_reset and sim.episode_events, as "
      << "launch/sim.toml runs it), gap-collect writes them; docs/RECORDING.md";
  } else {
    m << "no episode survived: " << r.episodes_seen << " seen";
    for (const auto& [k, v] : r.skipped) m << ", " << v << " " << k;
    if (r.skipped.count("unsuccessful") != 0 && !o.keep_unsuccessful) m << " (--all keeps unsuccessful ones)";
    if (!r.dropped.empty()) {
      m << "; dropped:";
      for (const auto& [k, v] : r.dropped) m << " " << k << "=" << v;
    }
  }
  return m.str();
}

}  // namespace

BuildReport build_dataset(const std::vector<std::string>& files, const std::string& out_dir,
                          const BuildOptions& options, const ProgressFn& progress) {
  const fs::path out = fs::path(out_dir).lexically_normal();
  if (out.empty() || !out.has_filename()) throw std::runtime_error("dataset: bad output directory '" + out_dir + "'");
  if (!replaceable(out))
    throw std::runtime_error("dataset: " + out_dir + " exists and is not a dataset (no manifest.json); not replacing it");
  // Beside the result, so that the final rename stays on one file system.
  const std::string tag = "." + out.filename().string() + ".partial-" + std::to_string(::getpid());
  const fs::path tmp = out.parent_path() / tag;
  std::error_code ec;
  fs::remove_all(tmp, ec);
  Builder b(tmp.string(), options);
  try {
    uint64_t total = 0;
    for (const auto& f : files) {
      const auto s = fs::file_size(f, ec);
      if (!ec) total += s;
    }
    uint64_t done = 0;
    for (const auto& f : files) {
      b.set_source(f);
      b.file(f, done, total, progress);
      const auto s = fs::file_size(f, ec);
      if (!ec) done += s;
    }
    if (!b.finish()) throw NoEpisodeError(no_episode_message(b.report, options), b.report);
    if (fs::exists(out)) {
      const fs::path old = out.parent_path() / ("." + out.filename().string() + ".old-" + std::to_string(::getpid()));
      fs::remove_all(old, ec);
      fs::rename(out, old);
      fs::rename(tmp, out);
      fs::remove_all(old, ec);
    } else {
      fs::rename(tmp, out);
    }
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return b.report;
}

}  // namespace gap::trainer
