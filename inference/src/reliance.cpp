// Modality reliance of a trained policy (reliance.hpp): camera swaps and state perturbations,
// offline on a dataset. Uses only the torch-free Policy API; part of gap::inference_torch.
#include "gap/inference/reliance.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "gap/common/atomic_file.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/proprio.hpp"
#include "gap/trainer_policy/loader.hpp"
#include "gap/trainer_policy/policy.hpp"

namespace gap::inference {

namespace {

namespace tp = gap::trainer_policy;
namespace tr = gap::trainer;
using Positions = std::vector<std::array<double, 3>>;

constexpr int kA = tr::kActionDim;

/// The first line of an exception's text (libtorch appends backtraces).
std::string first_line(const char* what) {
  const std::string s(what != nullptr ? what : "");
  return s.substr(0, s.find('\n'));
}

uint64_t splitmix64(uint64_t& x) {
  uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

double uniform01(uint64_t& x) { return (static_cast<double>(splitmix64(x) >> 11) + 0.5) * 0x1.0p-53; }

/// Fisher-Yates with splitmix64: the same order on every platform.
template <class T>
void shuffle(std::vector<T>& v, uint64_t seed) {
  uint64_t x = seed;
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[static_cast<size_t>(splitmix64(x) % i)]);
}

/// rho from `gap-train phases`: a non-empty "phases" section or any non-zero rho.
bool has_phase_labels(const tr::Dataset& ds) {
  const auto m = nlohmann::json::parse(ds.manifest_text(), nullptr, /*allow_exceptions=*/false);
  if (m.is_object() && m.contains("phases") && m["phases"].is_object() && !m["phases"].empty()) return true;
  for (int64_t i = 0; i < ds.num_samples(); ++i)
    if (ds.rho()[i] != 0.f) return true;
  return false;
}

/// Ordered pairs (A, B), A != B: from the val split if it has two episodes, else from all.
std::vector<std::pair<int, int>> choose_pairs(const tr::Dataset& ds, const RelianceOptions& o, std::string* source) {
  const int n = static_cast<int>(ds.episodes().size());
  if (!o.explicit_pairs.empty()) {
    for (const auto& [a, b] : o.explicit_pairs)
      if (a < 0 || b < 0 || a >= n || b >= n)
        throw std::runtime_error("reliance: pair (" + std::to_string(a) + ", " + std::to_string(b) +
                                 ") outside the dataset's " + std::to_string(n) + " episodes");
    *source = "explicit";
    return o.explicit_pairs;
  }
  std::vector<int> pool;
  for (int e = 0; e < n; ++e)
    if (ds.episodes()[static_cast<size_t>(e)].split == "val") pool.push_back(e);
  *source = "val";
  if (pool.size() < 2) {
    pool.clear();
    for (int e = 0; e < n; ++e) pool.push_back(e);
    *source = "all";
  }
  if (pool.size() < 2) throw std::runtime_error("reliance: the dataset needs at least two episodes to pair");
  std::vector<std::pair<int, int>> all;
  for (int a : pool)
    for (int b : pool)
      if (a != b) all.emplace_back(a, b);
  shuffle(all, o.seed);
  all.resize(std::min(all.size(), static_cast<size_t>(std::max(1, o.pairs))));
  return all;
}

/// (pair index, t) for every t < min(len A, len B); at most max_samples of them, drawn with the seed.
std::vector<std::pair<int, int64_t>> choose_samples(const tr::Dataset& ds, const std::vector<std::pair<int, int>>& pairs,
                                                    const RelianceOptions& o) {
  std::vector<std::pair<int, int64_t>> out;
  for (size_t p = 0; p < pairs.size(); ++p) {
    const int64_t n = std::min(ds.episodes()[static_cast<size_t>(pairs[p].first)].length,
                               ds.episodes()[static_cast<size_t>(pairs[p].second)].length);
    for (int64_t t = 0; t < n; ++t) out.emplace_back(static_cast<int>(p), t);
  }
  if (o.max_samples > 0 && static_cast<int64_t>(out.size()) > o.max_samples) {
    shuffle(out, o.seed ^ 0x5a17e5ULL);
    out.resize(static_cast<size_t>(o.max_samples));
    std::sort(out.begin(), out.end());
  }
  if (out.empty()) throw std::runtime_error("reliance: no samples (empty episodes)");
  return out;
}

/// The history of sample t: states of episode `se`, frames of episode `ie` at the same indices,
/// oldest first, the first repeated at the episode's start (as training does).
tp::Observation observation(const tr::Dataset& ds, const tr::EpisodeInfo& se, const tr::EpisodeInfo& ie, int64_t t,
                            int H) {
  tp::Observation o;
  o.width = ds.cameras()[0].width;
  o.height = ds.cameras()[0].height;
  const size_t fs = static_cast<size_t>(o.width) * static_cast<size_t>(o.height) * 3;
  o.images.resize(ds.cameras().size());
  for (int k = 0; k < H; ++k) {
    const int64_t j = std::max<int64_t>(0, t - (H - 1) + k);
    std::array<float, 7> s{};
    std::copy_n(ds.state() + (se.start + j) * tr::kStateDim, tr::kStateDim, s.begin());
    o.states.push_back(s);
    for (size_t c = 0; c < ds.cameras().size(); ++c) {
      const uint8_t* f = ds.images(c) + static_cast<size_t>(ie.start + j) * fs;
      o.images[c].emplace_back(f, f + fs);
    }
  }
  if (ds.ee_quat() != nullptr) std::copy_n(ds.ee_quat() + (se.start + t) * 4, 4, o.orientation.begin());
  return o;
}

/// theta of every history state replaced by that of the exact tool-down orientation, as a
/// fresh ProprioTracker computes it (so this follows the tracker's representation).
void set_tool_down(tp::Observation* o) {
  for (auto& s : o->states) {
    tr::ProprioTracker fresh;
    const double p[3] = {s[0], s[1], s[2]};
    const double q[4] = {0.0, 1.0, 0.0, 0.0};
    const tr::State7 d = fresh.update(p, q, s[6]);
    for (int k = 3; k < 6; ++k) s[static_cast<size_t>(k)] = d[static_cast<size_t>(k)];
  }
}

/// Gaussian noise (std `sigma` per axis) on the history's positions, from `seed`.
void add_position_noise(tp::Observation* o, double sigma, uint64_t seed) {
  uint64_t x = seed;
  for (auto& s : o->states)
    for (int k = 0; k < 3; ++k) {
      const double g = std::sqrt(-2.0 * std::log(uniform01(x))) * std::cos(2.0 * M_PI * uniform01(x));
      s[static_cast<size_t>(k)] = static_cast<float>(s[static_cast<size_t>(k)] + sigma * g);
    }
}

Positions positions(const float* actions, int L) {
  Positions p(static_cast<size_t>(L));
  for (int l = 0; l < L; ++l)
    for (int k = 0; k < 3; ++k) p[static_cast<size_t>(l)][static_cast<size_t>(k)] = actions[l * kA + k];
  return p;
}

double dist_mm(const std::array<double, 3>& a, const std::array<double, 3>& b, bool xy) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = xy ? 0.0 : a[2] - b[2];
  return 1000.0 * std::sqrt(dx * dx + dy * dy + dz * dz);
}

double mean_dist_mm(const Positions& a, const Positions& b) {
  double s = 0.0;
  for (size_t l = 0; l < a.size(); ++l) s += dist_mm(a[l], b[l], false);
  return a.empty() ? 0.0 : s / static_cast<double>(a.size());
}

std::optional<double> ratio(double num, double den) {
  if (!(den > 0.0) || !std::isfinite(num) || !std::isfinite(den)) return std::nullopt;
  return num / den;
}

/// `b_frame`: B's label in the policy's action frame, moved to A's reference (= b for an
/// absolute frame).
SwapStep swap_step(const std::array<double, 3>& pred, const std::array<double, 3>& a, const std::array<double, 3>& b,
                   const std::array<double, 3>& b_frame, double min_separation_mm) {
  SwapStep s;
  s.to_state_mm = dist_mm(pred, a, false);
  s.to_image_mm = dist_mm(pred, b, false);
  s.to_state_xy_mm = dist_mm(pred, a, true);
  s.to_image_xy_mm = dist_mm(pred, b, true);
  s.separation_mm = dist_mm(a, b, false);
  if (s.separation_mm >= min_separation_mm) s.follows_image = ratio(s.to_state_mm, s.to_state_mm + s.to_image_mm);
  if (dist_mm(a, b, true) >= min_separation_mm)
    s.follows_image_xy = ratio(s.to_state_xy_mm, s.to_state_xy_mm + s.to_image_xy_mm);
  s.to_image_frame_mm = dist_mm(pred, b_frame, false);
  s.separation_frame_mm = dist_mm(a, b_frame, false);
  if (s.separation_frame_mm >= min_separation_mm)
    s.follows_image_frame = ratio(s.to_state_mm, s.to_state_mm + s.to_image_frame_mm);
  return s;
}

/// B's label positions in the policy's action frame at A's reference: for a relative frame
/// B's motion from its own position p_B(t), started at p_A(t); unchanged for an absolute one.
Positions in_frame_of(const Positions& lb, const float* state_b, const float* state_a, bool relative) {
  Positions out = lb;
  if (relative)
    for (auto& p : out)
      for (size_t k = 0; k < 3; ++k) p[k] += static_cast<double>(state_a[k]) - static_cast<double>(state_b[k]);
  return out;
}

/// Mean change [mm] of the chunk's positions in the policy's action frame: for a relative
/// frame each chunk is taken relative to its own reference (the newest state's position),
/// and a difference within one float32 ulp of the values (the rounding of that addition,
/// done in float by Policy::act) counts as none.
double frame_move_mm(const Positions& p1, const std::array<float, 7>& s1, const Positions& p0,
                     const std::array<float, 7>& s0, bool relative) {
  double sum = 0.0;
  for (size_t l = 0; l < p1.size(); ++l) {
    double d2 = 0.0;
    for (size_t k = 0; k < 3; ++k) {
      const double r1 = relative ? s1[k] : 0.0, r0 = relative ? s0[k] : 0.0;
      double d = (p1[l][k] - r1) - (p0[l][k] - r0);
      if (relative) {
        const float m = static_cast<float>(std::max({std::fabs(p1[l][k]), std::fabs(p0[l][k]), std::fabs(r1), std::fabs(r0)}));
        if (std::fabs(d) <= static_cast<double>(std::nextafter(m, std::numeric_limits<float>::infinity()) - m)) d = 0.0;
      }
      d2 += d * d;
    }
    sum += 1000.0 * std::sqrt(d2);
  }
  return p1.empty() ? 0.0 : sum / static_cast<double>(p1.size());
}

struct Runner {
  const tr::Dataset& ds;
  tp::Policy& policy;
  const RelianceOptions& o;
  int H = 0, L = 0;
  bool relative = false;

  Positions act(const tp::Observation& obs) {
    try {
      return positions(policy.act(obs).actions.data(), L);
    } catch (const std::exception& e) {
      throw std::runtime_error("reliance: the policy failed: " + first_line(e.what()));
    }
  }

  RelianceSample evaluate(int pair, int a, int b, int64_t t) {
    const tr::EpisodeInfo& ea = ds.episodes()[static_cast<size_t>(a)];
    const tr::EpisodeInfo& eb = ds.episodes()[static_cast<size_t>(b)];
    RelianceSample r;
    r.pair = pair;
    r.episode_a = a;
    r.episode_b = b;
    r.t = t;
    r.rho = ds.rho()[ea.start + t];
    r.expert_phase = ds.expert_phase()[ea.start + t];
    const Positions la = positions(ds.action() + (ea.start + t) * L * kA, L);
    const Positions lb = positions(ds.action() + (eb.start + t) * L * kA, L);
    const tp::Observation nat = observation(ds, ea, ea, t, H);
    const Positions pn = act(nat);
    r.natural_mean_mm = mean_dist_mm(pn, la);
    r.natural_first_mm = dist_mm(pn.front(), la.front(), false);
    r.natural_last_mm = dist_mm(pn.back(), la.back(), false);

    const Positions ps = act(observation(ds, ea, eb, t, H));
    const Positions lbf = in_frame_of(lb, ds.state() + (eb.start + t) * tr::kStateDim,
                                      ds.state() + (ea.start + t) * tr::kStateDim, relative);
    r.swap_first = swap_step(ps.front(), la.front(), lb.front(), lbf.front(), o.min_separation_mm);
    r.swap_last = swap_step(ps.back(), la.back(), lb.back(), lbf.back(), o.min_separation_mm);
    r.swap_move_mm = mean_dist_mm(ps, pn);

    tp::Observation td = nat;
    set_tool_down(&td);
    r.tool_down_move_mm = frame_move_mm(act(td), td.states.back(), pn, nat.states.back(), relative);
    r.tool_down_ratio = ratio(r.tool_down_move_mm, r.natural_mean_mm);

    tp::Observation pnz = nat;
    uint64_t key = o.seed * 0x2545f4914f6cdd1dULL + static_cast<uint64_t>(a) * 0x9e3779b97f4a7c15ULL +
                   static_cast<uint64_t>(t) * 0xd1b54a32d192ed03ULL;
    add_position_noise(&pnz, o.noise_m, splitmix64(key));
    r.position_noise_move_mm = frame_move_mm(act(pnz), pnz.states.back(), pn, nat.states.back(), relative);
    r.position_noise_ratio = ratio(r.position_noise_move_mm, r.natural_mean_mm);
    return r;
  }
};

/// Expert phase names by index, from every episode's table ("a|b" where episodes disagree).
std::vector<std::string> phase_names(const tr::Dataset& ds) {
  std::vector<std::string> names;
  for (const auto& e : ds.episodes())
    for (size_t i = 0; i < e.phase_names.size(); ++i) {
      if (names.size() <= i) names.resize(i + 1);
      std::string& n = names[i];
      if (n.empty()) n = e.phase_names[i];
      else if (("|" + n + "|").find("|" + e.phase_names[i] + "|") == std::string::npos) n += "|" + e.phase_names[i];
    }
  return names;
}

void check_options(const RelianceOptions& o) {
  if (o.pairs < 1) throw std::invalid_argument("reliance: pairs must be >= 1");
  if (o.max_samples < 0) throw std::invalid_argument("reliance: max_samples must be >= 0");
  if (!(o.noise_m >= 0.0) || !std::isfinite(o.noise_m)) throw std::invalid_argument("reliance: noise must be >= 0");
  if (!(o.min_separation_mm >= 0.0)) throw std::invalid_argument("reliance: min_separation_mm must be >= 0");
}

}  // namespace

RelianceResult run_reliance(const RelianceOptions& o, void (*log)(const char*)) {
  check_options(o);
  const auto t0 = std::chrono::steady_clock::now();
  tp::Policy policy = [&] {
    try {
      return tp::Policy::load(o.policy, o.device, o.threads);
    } catch (const std::exception& e) {
      throw std::runtime_error(first_line(e.what()));
    }
  }();
  const tp::ModelConfig& c = policy.config();
  const tr::Dataset ds = tr::Dataset::open(o.data);
  tp::check_dataset_matches(ds, c);
  RelianceResult r;
  r.options = o;
  r.policy_method = tp::to_string(c.method);
  r.policy_fusion = tp::to_string(c.fusion);
  r.action_frame = tp::to_string(c.action_frame);
  r.preset = c.preset;
  r.history = c.history;
  r.horizon = c.horizon;
  r.cameras = c.cameras;
  r.phase_labels = has_phase_labels(ds);
  r.phase_names = phase_names(ds);
  r.pairs = choose_pairs(ds, o, &r.pair_source);
  const auto todo = choose_samples(ds, r.pairs, o);
  Runner run{ds, policy, o, c.history, c.horizon, c.action_frame != tp::ActionFrame::kAbsolute};
  for (size_t i = 0; i < todo.size(); ++i) {
    const auto& [p, t] = todo[i];
    r.samples.push_back(run.evaluate(p, r.pairs[static_cast<size_t>(p)].first, r.pairs[static_cast<size_t>(p)].second, t));
    if (log != nullptr && (i + 1 == todo.size() || (i + 1) % 200 == 0)) {
      char line[96];
      std::snprintf(line, sizeof(line), "reliance: %zu/%zu samples", i + 1, todo.size());
      log(line);
    }
  }
  r.groups = group_reliance(r.samples, r.phase_labels, r.phase_names);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

// ---------------------------------------------------------------------------------------------
// Grouping and summaries.

namespace {

using Getter = std::function<std::optional<double>(const RelianceSample&)>;

const std::vector<std::pair<std::string, Getter>>& metrics() {
  static const std::vector<std::pair<std::string, Getter>> m = [] {
    std::vector<std::pair<std::string, Getter>> v = {
        {"natural_mean_mm", [](const RelianceSample& s) { return std::optional<double>(s.natural_mean_mm); }},
        {"natural_first_mm", [](const RelianceSample& s) { return std::optional<double>(s.natural_first_mm); }},
        {"natural_last_mm", [](const RelianceSample& s) { return std::optional<double>(s.natural_last_mm); }},
        {"swap_move_mm", [](const RelianceSample& s) { return std::optional<double>(s.swap_move_mm); }}};
    for (const char* which : {"last", "first"}) {
      const bool last = std::string(which) == "last";
      auto step = [last](const RelianceSample& s) -> const SwapStep& { return last ? s.swap_last : s.swap_first; };
      const std::string p = std::string("swap_") + which + "_";
      v.emplace_back(p + "follows_image", [step](const RelianceSample& s) { return step(s).follows_image; });
      v.emplace_back(p + "follows_image_xy", [step](const RelianceSample& s) { return step(s).follows_image_xy; });
      v.emplace_back(p + "follows_image_frame", [step](const RelianceSample& s) { return step(s).follows_image_frame; });
      v.emplace_back(p + "to_state_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).to_state_mm); });
      v.emplace_back(p + "to_image_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).to_image_mm); });
      v.emplace_back(p + "to_state_xy_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).to_state_xy_mm); });
      v.emplace_back(p + "to_image_xy_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).to_image_xy_mm); });
      v.emplace_back(p + "separation_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).separation_mm); });
      v.emplace_back(p + "to_image_frame_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).to_image_frame_mm); });
      v.emplace_back(p + "separation_frame_mm", [step](const RelianceSample& s) { return std::optional<double>(step(s).separation_frame_mm); });
    }
    v.emplace_back("tool_down_move_mm", [](const RelianceSample& s) { return std::optional<double>(s.tool_down_move_mm); });
    v.emplace_back("tool_down_ratio", [](const RelianceSample& s) { return s.tool_down_ratio; });
    v.emplace_back("position_noise_move_mm", [](const RelianceSample& s) { return std::optional<double>(s.position_noise_move_mm); });
    v.emplace_back("position_noise_ratio", [](const RelianceSample& s) { return s.position_noise_ratio; });
    return v;
  }();
  return m;
}

/// Non-finite values count as undefined, so nothing downstream ever sees a NaN.
MetricSummary summarize(const std::vector<const RelianceSample*>& samples, const Getter& get) {
  std::vector<double> v;
  MetricSummary m;
  for (const RelianceSample* s : samples) {
    const std::optional<double> x = get(*s);
    if (x && std::isfinite(*x)) v.push_back(*x);
    else ++m.undefined;
  }
  m.count = static_cast<int64_t>(v.size());
  if (v.empty()) return m;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  m.median = n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  double sum = 0.0;
  for (double x : v) sum += x;
  m.mean = sum / static_cast<double>(n);
  return m;
}

RelianceGroup make_group(std::string kind, std::string key, std::string name, const std::vector<const RelianceSample*>& s) {
  RelianceGroup g;
  g.kind = std::move(kind);
  g.key = std::move(key);
  g.name = std::move(name);
  g.samples = static_cast<int64_t>(s.size());
  for (const auto& [metric, get] : metrics()) g.metrics[metric] = summarize(s, get);
  return g;
}

}  // namespace

const std::vector<std::string>& reliance_metric_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& m : metrics()) n.push_back(m.first);
    return n;
  }();
  return names;
}

std::vector<RelianceGroup> group_reliance(const std::vector<RelianceSample>& samples, bool phase_labels,
                                          const std::vector<std::string>& names) {
  std::vector<const RelianceSample*> all, hi, lo;
  std::map<int, std::vector<const RelianceSample*>> by_phase;
  for (const auto& s : samples) {
    all.push_back(&s);
    (s.rho > 0.5f ? hi : lo).push_back(&s);
    by_phase[s.expert_phase].push_back(&s);
  }
  std::vector<RelianceGroup> g;
  g.push_back(make_group("all", "all", "all", all));
  if (phase_labels) {
    g.push_back(make_group("rho", "transition", "transition (rho > 0.5)", hi));
    g.push_back(make_group("rho", "steady", "steady (rho <= 0.5)", lo));
  }
  for (const auto& [idx, s] : by_phase) {
    if (idx < 0) continue;
    const std::string name = static_cast<size_t>(idx) < names.size() && !names[static_cast<size_t>(idx)].empty()
                                 ? names[static_cast<size_t>(idx)]
                                 : "phase " + std::to_string(idx);
    g.push_back(make_group("expert_phase", std::to_string(idx), name, s));
  }
  if (by_phase.count(-1) > 0) g.push_back(make_group("expert_phase", "-1", "unknown phase", by_phase[-1]));
  return g;
}

// ---------------------------------------------------------------------------------------------
// Output.

namespace {

using ojson = nlohmann::ordered_json;

ojson opt_json(const std::optional<double>& v) { return v && std::isfinite(*v) ? ojson(*v) : ojson(nullptr); }

ojson swap_json(const SwapStep& s) {
  return {{"to_state_mm", s.to_state_mm},       {"to_image_mm", s.to_image_mm},
          {"to_state_xy_mm", s.to_state_xy_mm}, {"to_image_xy_mm", s.to_image_xy_mm},
          {"separation_mm", s.separation_mm},   {"follows_image", opt_json(s.follows_image)},
          {"follows_image_xy", opt_json(s.follows_image_xy)}, {"to_image_frame_mm", s.to_image_frame_mm},
          {"separation_frame_mm", s.separation_frame_mm},     {"follows_image_frame", opt_json(s.follows_image_frame)}};
}

ojson sample_json(const RelianceSample& s) {
  return {{"pair", s.pair},
          {"episode_a", s.episode_a},
          {"episode_b", s.episode_b},
          {"t", s.t},
          {"rho", s.rho},
          {"expert_phase", s.expert_phase},
          {"natural_mean_mm", s.natural_mean_mm},
          {"natural_first_mm", s.natural_first_mm},
          {"natural_last_mm", s.natural_last_mm},
          {"swap_first", swap_json(s.swap_first)},
          {"swap_last", swap_json(s.swap_last)},
          {"swap_move_mm", s.swap_move_mm},
          {"tool_down_move_mm", s.tool_down_move_mm},
          {"tool_down_ratio", opt_json(s.tool_down_ratio)},
          {"position_noise_move_mm", s.position_noise_move_mm},
          {"position_noise_ratio", opt_json(s.position_noise_ratio)}};
}

ojson group_json(const RelianceGroup& g) {
  ojson m = ojson::object();
  for (const auto& name : reliance_metric_names()) {
    const MetricSummary& s = g.metrics.at(name);
    m[name] = {{"count", s.count}, {"undefined", s.undefined}, {"median", opt_json(s.median)}, {"mean", opt_json(s.mean)}};
  }
  return {{"kind", g.kind}, {"key", g.key}, {"name", g.name}, {"samples", g.samples}, {"metrics", m}};
}

}  // namespace

std::string reliance_json(const RelianceResult& r) {
  const RelianceOptions& o = r.options;
  ojson j;
  j["format"] = "gap-reliance";
  j["version"] = 1;
  j["policy"] = o.policy;
  j["data"] = o.data;
  j["policy_method"] = r.policy_method;
  j["policy_fusion"] = r.policy_fusion;
  j["action_frame"] = r.action_frame;
  j["preset"] = r.preset;
  j["history"] = r.history;
  j["horizon"] = r.horizon;
  j["cameras"] = r.cameras;
  j["options"] = {{"pairs", o.pairs},         {"max_samples", o.max_samples}, {"seed", o.seed},
                  {"noise_m", o.noise_m},     {"min_separation_mm", o.min_separation_mm},
                  {"threads", o.threads},     {"device", o.device}};
  j["pair_source"] = r.pair_source;
  j["pairs"] = ojson::array();
  for (const auto& [a, b] : r.pairs) j["pairs"].push_back({a, b});
  j["phase_labels"] = r.phase_labels;
  j["phase_names"] = r.phase_names;
  j["samples_evaluated"] = static_cast<int64_t>(r.samples.size());
  j["seconds"] = r.seconds;
  j["groups"] = ojson::array();
  for (const auto& g : r.groups) j["groups"].push_back(group_json(g));
  j["samples"] = ojson::array();
  for (const auto& s : r.samples) j["samples"].push_back(sample_json(s));
  return j.dump(2);
}

namespace {

std::string num(const std::optional<double>& v, int decimals = 1) {
  if (!v) return "-";
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, *v);
  return buf;
}

std::string median(const RelianceGroup& g, const std::string& metric, int decimals = 1) {
  return num(g.metrics.at(metric).median, decimals);
}

}  // namespace

std::string reliance_table(const RelianceResult& r) {
  std::string s = "| group (" + r.policy_method + " policy, " + r.action_frame + " frame) | n | natural err mm | "
                  "swap: last to state / image mm | follows image (last) | in the action frame | n defined | "
                  "tool_down move mm (x err) | position_noise move mm (x err) |\n"
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& g : r.groups) {
    s += "| " + g.name + " | " + std::to_string(g.samples) + " | " + median(g, "natural_mean_mm") + " | " +
         median(g, "swap_last_to_state_mm") + " / " + median(g, "swap_last_to_image_mm") + " | " +
         median(g, "swap_last_follows_image", 2) + " | " + median(g, "swap_last_follows_image_frame", 2) + " | " +
         std::to_string(g.metrics.at("swap_last_follows_image").count) + " | " + median(g, "tool_down_move_mm", 2) +
         " (" + median(g, "tool_down_ratio", 2) + ") | " + median(g, "position_noise_move_mm", 2) + " (" +
         median(g, "position_noise_ratio", 2) + ") |\n";
  }
  s += "\nMedians over samples; 'natural err' is the mean over the chunk's steps of |prediction - label|; "
       "'follows image' = d(state's label) / (d(state's label) + d(image's label)) at the chunk's last step "
       "(1: the image's episode, 0: the state's; undefined where the two labels are closer than " +
       num(r.options.min_separation_mm, 0) +
       " mm); 'in the action frame' compares with B's motion started at A's position (for a relative frame the "
       "policy predicts offsets from the state's position, which pulls the absolute score towards 0).\n";
  return s;
}

std::string reliance_summary(const RelianceResult& r, const std::string& out_dir) {
  const RelianceGroup& g = r.groups.front();
  char numbers[320];
  std::snprintf(numbers, sizeof(numbers),
                "%zu samples from %zu %s pairs; last step follows the image %s (in the action frame %s; median of "
                "%lld defined); natural error %s mm; tool_down moves it %s mm (%s x error), position_noise %s mm",
                r.samples.size(), r.pairs.size(), r.pair_source.c_str(), median(g, "swap_last_follows_image", 2).c_str(),
                median(g, "swap_last_follows_image_frame", 2).c_str(),
                static_cast<long long>(g.metrics.at("swap_last_follows_image").count),
                median(g, "natural_mean_mm").c_str(), median(g, "tool_down_move_mm", 2).c_str(),
                median(g, "tool_down_ratio", 2).c_str(), median(g, "position_noise_move_mm", 2).c_str());
  return "reliance of " + r.options.policy + " (" + r.policy_method + ") on " + r.options.data + ": " + numbers +
         "; wrote " + out_dir + "/reliance.json and " + out_dir + "/reliance.md";
}

void write_reliance(const RelianceResult& r, const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error("reliance: cannot create " + dir + ": " + ec.message());
  gap::write_file_atomic((std::filesystem::path(dir) / "reliance.json").string(), reliance_json(r) + "\n");
  gap::write_file_atomic((std::filesystem::path(dir) / "reliance.md").string(), reliance_table(r));
}

}  // namespace gap::inference
