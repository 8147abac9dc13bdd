// Gathering a study (gather.hpp): study.json, study.md, study.png.
#include "gap/study/gather.hpp"

#include "json_file.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <tuple>

#include "gap/common/atomic_file.hpp"
#include "gap/common/plot.hpp"
#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"
#include "gap/study/runner.hpp"
#include "gap/study/stats.hpp"

namespace gap::study {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Rollout {
  int64_t seed = 0, episode = 0, placement_seed = 0;
  bool success = false;
};

/// gap-eval's results.json (eval_report.hpp): only the fields the statistics need.
std::vector<Rollout> read_rollouts(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<Rollout> out;
  try {
    const json j = json::parse(in);
    for (const auto& r : j.at("rollouts")) {
      Rollout x;
      x.seed = r.at("seed").get<int64_t>();
      x.episode = r.at("episode").get<int64_t>();
      x.placement_seed = r.at("placement_seed").get<int64_t>();
      x.success = r.at("success").get<bool>();
      out.push_back(x);
    }
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": not gap-eval's results.json: " + e.what());
  }
  return out;
}

std::string fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

/// Results of one method in one (task, setting): per training seed.
struct MethodCell {
  std::map<int64_t, std::vector<Rollout>> by_seed;
  int64_t successes() const {
    int64_t s = 0;
    for (const auto& [seed, v] : by_seed)
      for (const auto& r : v) s += r.success;
    return s;
  }
  int64_t rollouts() const {
    int64_t n = 0;
    for (const auto& [seed, v] : by_seed) n += static_cast<int64_t>(v.size());
    return n;
  }
  std::vector<double> seed_rates() const {
    std::vector<double> rates;
    for (const auto& [seed, v] : by_seed) {
      int64_t s = 0;
      for (const auto& r : v) s += r.success;
      if (!v.empty()) rates.push_back(100.0 * static_cast<double>(s) / static_cast<double>(v.size()));
    }
    return rates;
  }
};

using Key = std::tuple<std::string, std::string, std::string>;  // task, setting, method

/// A number at `path` (keys; "#kind=value" picks the array element whose "kind" is value)
/// in `j`, NaN where it is missing or not a number: a format change shows as "-", not a crash.
double number_at(const json& j, const std::vector<std::string>& path) {
  const json* at = &j;
  for (const auto& key : path) {
    if (!key.empty() && key[0] == '#') {
      const size_t eq = key.find('=');
      const std::string field = key.substr(1, eq - 1), value = key.substr(eq + 1);
      if (!at->is_array()) return NAN;
      const json* found = nullptr;
      for (const auto& el : *at)
        if (el.is_object() && el.contains(field) && el[field].is_string() && el[field].get<std::string>() == value) found = &el;
      if (found == nullptr) return NAN;
      at = found;
    } else {
      if (!at->is_object() || !at->contains(key)) return NAN;
      at = &(*at)[key];
    }
  }
  return at->is_number() ? at->get<double>() : NAN;
}

/// The mechanism measurements of one analysis cell: name -> value (docs/study.md).
std::map<std::string, double> analysis_values(const std::string& kind, const json& j) {
  std::map<std::string, double> v;
  if (kind == "reliance") {
    // "follows image" in the policy's action frame (docs/inference.md), median over samples.
    v["follows_image_all"] = number_at(j, {"groups", "#key=all", "metrics", "swap_last_follows_image_frame", "median"});
    v["follows_image_transition"] = number_at(j, {"groups", "#key=transition", "metrics", "swap_last_follows_image_frame", "median"});
    v["follows_image_steady"] = number_at(j, {"groups", "#key=steady", "metrics", "swap_last_follows_image_frame", "median"});
    v["tool_down_ratio"] = number_at(j, {"groups", "#key=all", "metrics", "tool_down_ratio", "median"});
  } else {
    v["probe_zv_val_mse"] = number_at(j, {"probes", "#features=vision", "val_mse", "all"});
    v["probe_zs_val_mse"] = number_at(j, {"probes", "#features=proprio", "val_mse", "all"});
    v["mean_baseline_val_mse"] = number_at(j, {"baseline_val_mse", "all"});
    v["policy_val_mse"] = number_at(j, {"policy_val_mse", "all"});
  }
  return v;
}

/// A train cell's diagnostics from its policy.ckpt.jsonl (docs/policy.md, "Diagnostics"): the
/// last epoch's val loss; over the epochs with GAP on (the first gap.active_fraction of them,
/// the same epochs for every method) the mean of adam_proprio_hi / _lo (the proprioception
/// update due to transition / other samples) and of grad_proprio_hi / _lo; -1 fields skipped.
std::map<std::string, double> train_values(const std::string& path) {
  std::ifstream in(path);
  std::map<std::string, double> v;
  if (!in) return v;
  std::vector<json> epochs;
  double fraction = 0.5;
  int64_t planned = 0;
  std::string line;
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, /*allow_exceptions=*/false);
    if (!j.is_object()) continue;
    if (j.value("type", "") == "header") {
      fraction = number_at(j, {"options", "gap", "active_fraction"});
      planned = static_cast<int64_t>(number_at(j, {"options", "epochs"}));
    } else if (j.contains("epoch")) {
      epochs.push_back(j);
    }
  }
  if (epochs.empty()) return v;
  v["val_loss"] = number_at(epochs.back(), {"val_loss"});
  if (!std::isfinite(fraction)) fraction = 0.5;
  const int64_t on = std::max<int64_t>(1, static_cast<int64_t>(std::lround(fraction * static_cast<double>(std::max<int64_t>(planned, 1)))));
  for (const char* k : {"adam_proprio_hi", "adam_proprio_lo", "grad_proprio_hi", "grad_proprio_lo"}) {
    double sum = 0;
    int n = 0;
    for (const auto& e : epochs) {
      const double x = number_at(e, {k});
      if (number_at(e, {"epoch"}) < static_cast<double>(on) && std::isfinite(x) && x >= 0) sum += x, ++n;
    }
    v[k] = n ? sum / n : NAN;
  }
  v["adam_proprio_hi_over_lo"] = v["adam_proprio_hi"] / v["adam_proprio_lo"];
  return v;
}

std::string mean_std_text(const std::vector<double>& values, int digits) {
  std::vector<double> finite;
  for (double x : values)
    if (std::isfinite(x)) finite.push_back(x);
  if (finite.empty()) return "-";
  std::string t = fixed(mean(finite), digits);
  if (finite.size() > 1) t += " +- " + fixed(sample_std(finite), digits);
  return t;
}

void draw_plot(const Grid& g, const std::map<Key, MethodCell>& table, const std::string& path) {
  std::vector<std::pair<std::string, std::string>> columns;  // (task, setting)
  for (const auto& t : g.tasks)
    for (const auto& s : g.settings) columns.emplace_back(t, s.name);
  const int width = std::max(720, 260 + 130 * static_cast<int>(columns.size())), height = 520;
  plot::Figure fig(width, height);
  // tab10, then black and two light tones: 12 methods (an ablation grid) without a repeat.
  const std::vector<plot::Color> palette = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44},   {214, 39, 40},
                                            {148, 103, 189}, {140, 86, 75}, {227, 119, 194}, {127, 127, 127},
                                            {188, 189, 34}, {23, 190, 207}, {0, 0, 0},     {255, 187, 120}};
  plot::Panel p;
  p.title = g.name + ": success %, mean +- std over seeds";  // fits the 720 px figure
  p.x_min = -0.5;
  p.x_max = static_cast<double>(columns.size()) - 0.5;
  p.y_min = 0;
  p.y_max = 105;  // error bars at 100 stay visible
  p.y_ticks = {0, 20, 40, 60, 80, 100};
  p.y_label = "success %";
  for (size_t c = 0; c < columns.size(); ++c) {
    p.x_ticks.push_back(static_cast<double>(c));
    p.x_tick_names.push_back(columns[c].first + "\n" + columns[c].second);
  }
  const double spread = 0.6 / static_cast<double>(std::max<size_t>(1, g.methods.size()));
  struct Bar {
    double x, mean, std;
    plot::Color color;
  };
  std::vector<Bar> bars;
  for (size_t m = 0; m < g.methods.size(); ++m) {
    const plot::Color color = palette[m % palette.size()];
    bool named = false;
    for (size_t c = 0; c < columns.size(); ++c) {
      auto it = table.find(Key{columns[c].first, columns[c].second, g.methods[m].name});
      if (it == table.end() || it->second.rollouts() == 0) continue;
      const auto rates = it->second.seed_rates();
      const double x = static_cast<double>(c) + (static_cast<double>(m) - (static_cast<double>(g.methods.size()) - 1) / 2) * spread;
      plot::Series s;
      s.name = named ? "" : g.methods[m].name;
      named = true;
      s.color = color;
      s.x = {x};
      s.y = {mean(rates)};
      s.markers = true;
      p.series.push_back(s);
      bars.push_back({x, mean(rates), sample_std(rates), color});
    }
  }
  const plot::Mapping map = fig.draw(p, {0, 0, width, height}).mapping;
  for (const auto& b : bars) {
    const int x = map.px(b.x), y0 = map.py(std::max(0.0, b.mean - b.std)), y1 = map.py(std::min(100.0, b.mean + b.std));
    fig.line(x, y0, x, y1, b.color, 2);
    fig.line(x - 5, y0, x + 5, y0, b.color, 2);
    fig.line(x - 5, y1, x + 5, y1, b.color, 2);
  }
  fig.save_png(path);
}

}  // namespace

GatherSummary gather(const std::string& out_dir_in) {
  const std::string out_dir = fs::absolute(out_dir_in).lexically_normal().string();
  const Grid g = load_grid(out_dir + "/grid.toml");
  const std::vector<Cell> cells = plan_cells(g);
  GatherSummary sum;
  sum.cells = cells.size();

  json jcells = json::array();
  std::map<Key, MethodCell> table;
  std::map<std::pair<std::string, std::string>, std::map<std::string, std::vector<double>>> mechanism, training;  // (task, method)
  struct StageCost {
    size_t cells = 0;
    double wall = 0, cpu = 0, overhead = 0, max_fraction = 0;
  };
  std::map<std::string, StageCost> cost;
  for (const auto& c : cells) {
    json jc = {{"index", c.index}, {"id", c.id}, {"stage", stage_name(c.stage)}, {"task", c.task}};
    if (c.stage != Stage::kData) jc["method"] = c.method, jc["train_seed"] = c.train_seed;
    if (c.stage == Stage::kEval) jc["setting"] = c.setting;
    if (c.stage == Stage::kAnalysis) jc["analysis"] = c.analysis;
    const bool done = cell_done(out_dir, c);
    jc["done"] = done;
    if (done) {
      ++sum.cells_done;
      const json d = detail::read_json_file(cell_dir(out_dir, c) + "/done.json");
      const double wall = d.value("wall_s", 0.0), overhead = d.value("runner_overhead_s", 0.0);
      jc["wall_s"] = wall;
      jc["children_cpu_s"] = d.value("children_cpu_s", 0.0);
      jc["runner_overhead_s"] = overhead;
      jc["runner_cpu_s"] = d.value("runner_cpu_s", 0.0);
      jc["host"] = d.value("host", "");
      StageCost& sc = cost[stage_name(c.stage)];
      ++sc.cells;
      sc.wall += wall;
      sc.cpu += d.value("children_cpu_s", 0.0);
      sc.overhead += overhead;
      if (wall > 0) sc.max_fraction = std::max(sc.max_fraction, overhead / wall);
      if (c.stage == Stage::kEval) {
        const auto rollouts = read_rollouts(cell_dir(out_dir, c) + "/results.json");
        int64_t s = 0;
        for (const auto& r : rollouts) s += r.success;
        const int64_t n = static_cast<int64_t>(rollouts.size());
        const Interval w = wilson_interval(s, n);
        jc["successes"] = s;
        jc["rollouts"] = n;
        jc["success_percent"] = n ? 100.0 * static_cast<double>(s) / static_cast<double>(n) : 0.0;
        jc["wilson95_percent"] = {100 * w.low, 100 * w.high};
        table[Key{c.task, c.setting, c.method}].by_seed[c.train_seed] = rollouts;
      }
      if (c.stage == Stage::kTrain) {
        const auto values = train_values(cell_dir(out_dir, c) + "/policy.ckpt.jsonl");
        json jv = json::object();
        for (const auto& [k, x] : values) {
          jv[k] = std::isfinite(x) ? json(x) : json(nullptr);
          training[{c.task, c.method}][k].push_back(x);
        }
        training[{c.task, c.method}]["wall_s"].push_back(d.value("wall_s", NAN));
        jc["values"] = jv;
      }
      if (c.stage == Stage::kAnalysis) {
        const auto values = analysis_values(c.analysis, detail::read_json_file(cell_dir(out_dir, c) + "/" + cell_product(c)));
        json jv = json::object();
        for (const auto& [k, x] : values) {
          jv[k] = std::isfinite(x) ? json(x) : json(nullptr);
          mechanism[{c.task, c.method}][k].push_back(x);
        }
        jc["values"] = jv;
      }
    }
    jcells.push_back(jc);
  }

  std::ostringstream md;
  md << "## " << g.name << ": success [%], mean +- std over training seeds\n\n"
     << "Each entry: mean +- sample std of the per-seed success rates (n = training seeds), then the 95% Wilson "
        "interval of all its rollouts pooled. Cells: "
     << sum.cells_done << " of " << sum.cells << " finished.\n\n| method |";
  for (const auto& t : g.tasks)
    for (const auto& s : g.settings) md << " " << t << " " << s.name << " |";
  md << "\n| --- |";
  for (size_t i = 0; i < g.tasks.size() * g.settings.size(); ++i) md << " --- |";
  md << "\n";
  json jtable = json::array();
  for (const auto& m : g.methods) {
    md << "| " << m.name << " |";
    for (const auto& t : g.tasks)
      for (const auto& s : g.settings) {
        auto it = table.find(Key{t, s.name, m.name});
        if (it == table.end() || it->second.rollouts() == 0) {
          md << " - |";
          continue;
        }
        const MethodCell& mc = it->second;
        const auto rates = mc.seed_rates();
        const Interval w = wilson_interval(mc.successes(), mc.rollouts());
        md << " " << fixed(mean(rates), 1) << " +- " << fixed(sample_std(rates), 1) << " (n=" << rates.size() << ") ["
           << fixed(100 * w.low, 1) << ", " << fixed(100 * w.high, 1) << "] |";
        jtable.push_back({{"task", t}, {"setting", s.name}, {"method", m.name}, {"seeds", rates.size()},
                          {"per_seed_percent", rates}, {"mean_percent", mean(rates)}, {"std_percent", sample_std(rates)},
                          {"successes", mc.successes()}, {"rollouts", mc.rollouts()},
                          {"wilson95_percent", {100 * w.low, 100 * w.high}}});
      }
    md << "\n";
  }

  json jcmp = json::array();
  // Bonferroni over the grid's comparisons: each at 1 - 0.05 / k keeps the family's error at 5%.
  const double family_level = 1.0 - 0.05 / static_cast<double>(std::max<size_t>(1, g.stats.comparisons.size()));
  if (!g.stats.comparisons.empty()) {
    md << "\n## Paired differences [points]\n\n"
       << "a - b over the rollouts both have (same training seed, eval seed, episode, placement seed); 95% interval "
          "from a two-level bootstrap (training seeds, then rollouts; "
       << g.stats.bootstrap_samples << " replicates, seed " << g.stats.bootstrap_seed
       << "). Rollouts needed: per method, to detect the observed rates' difference with a two-sided two-proportion "
          "test at alpha 0.05 with power 0.8.\n\n"
       << "The second interval pools the training seeds (rollouts resampled only): the difference between the two "
          "shows how much of the uncertainty is the training seed's.\n\n"
       << "With several tasks, a row \"all N tasks\" pools them: every pair of every task, each task kept as a "
          "stratum (its training seeds redrawn within it, the tasks never), so the interval is for the mean effect "
          "over these tasks.\n\n"
       << "With k comparisons, the last interval is at level 1 - 0.05 / k (Bonferroni, k = " << g.stats.comparisons.size()
       << " here): read a difference as shown for the whole family of comparisons in a task and setting only when "
          "that interval excludes 0.\n\n"
       << "| task | setting | a - b | difference | 95% CI | 95% CI, rollouts only | pairs (seeds) | a | b | rollouts needed | "
       << fixed(100 * family_level, 2) << "% CI (family) |\n"
       << "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  }
  // One row: a - b over `pairs` (stratum = task when tasks are pooled).
  auto compare = [&](const std::string& task, const std::string& setting, const std::string& a, const std::string& b,
                     const std::vector<PairedOutcome>& pairs, int64_t sa, int64_t sb, int64_t unpaired_a, int64_t unpaired_b) {
    const PairedDifference d = paired_bootstrap(pairs, g.stats.bootstrap_samples, static_cast<uint64_t>(g.stats.bootstrap_seed));
    // The same with the training seeds pooled (tasks kept): the interval if only the rollouts varied.
    std::vector<PairedOutcome> pooled = pairs;
    for (auto& p : pooled) p.group = 0;
    const PairedDifference dr = paired_bootstrap(pooled, g.stats.bootstrap_samples, static_cast<uint64_t>(g.stats.bootstrap_seed));
    const PairedDifference df =
        paired_bootstrap(pairs, g.stats.bootstrap_samples, static_cast<uint64_t>(g.stats.bootstrap_seed), family_level);
    const double n = static_cast<double>(pairs.size());
    const double pa = static_cast<double>(sa) / n, pb = static_cast<double>(sb) / n;
    const int64_t needed = rollouts_to_detect(pa, pb);
    json row = {{"task", task}, {"setting", setting}, {"a", a}, {"b", b}, {"pairs", d.pairs}, {"train_seeds", d.groups},
                {"a_percent", 100 * pa}, {"b_percent", 100 * pb}, {"difference_points", 100 * d.difference},
                {"ci95_points", {100 * d.ci.low, 100 * d.ci.high}},
                {"ci95_points_rollouts_only", {100 * dr.ci.low, 100 * dr.ci.high}},
                {"rollouts_needed_per_method", needed < 0 ? json(nullptr) : json(needed)},
                {"ci_family_points", {100 * df.ci.low, 100 * df.ci.high}}, {"ci_family_level", family_level},
                {"unpaired_a", unpaired_a}, {"unpaired_b", unpaired_b}};
    if (d.strata > 1) row["tasks_pooled"] = d.strata;
    jcmp.push_back(row);
    md << "| " << task << " | " << setting << " | " << a << " - " << b << " | " << (d.difference >= 0 ? "+" : "")
       << fixed(100 * d.difference, 1) << " | [" << fixed(100 * d.ci.low, 1) << ", " << fixed(100 * d.ci.high, 1)
       << "] | [" << fixed(100 * dr.ci.low, 1) << ", " << fixed(100 * dr.ci.high, 1) << "] | " << d.pairs << " ("
       << d.groups << ") | " << fixed(100 * pa, 1) << " | " << fixed(100 * pb, 1) << " | "
       << (needed < 0 ? std::string("- (no difference)") : std::to_string(needed)) << " | [" << fixed(100 * df.ci.low, 1)
       << ", " << fixed(100 * df.ci.high, 1) << "] |\n";
  };
  for (const auto& [a, b] : g.stats.comparisons)
    for (const auto& s : g.settings) {
      std::vector<PairedOutcome> all_tasks;
      int64_t all_sa = 0, all_sb = 0, all_ua = 0, all_ub = 0;
      size_t tasks_with_pairs = 0;
      for (size_t ti = 0; ti < g.tasks.size(); ++ti) {
        const std::string& t = g.tasks[ti];
        auto ia = table.find(Key{t, s.name, a}), ib = table.find(Key{t, s.name, b});
        if (ia == table.end() || ib == table.end()) continue;
        std::map<std::tuple<int64_t, int64_t, int64_t, int64_t>, bool> of_b;
        for (const auto& [seed, v] : ib->second.by_seed)
          for (const auto& r : v) of_b[{seed, r.seed, r.episode, r.placement_seed}] = r.success;
        std::vector<PairedOutcome> pairs;
        int64_t sa = 0, sb = 0;
        for (const auto& [seed, v] : ia->second.by_seed)
          for (const auto& r : v) {
            auto it = of_b.find({seed, r.seed, r.episode, r.placement_seed});
            if (it == of_b.end()) continue;
            pairs.push_back({seed, r.success, it->second, static_cast<int64_t>(ti)});
            sa += r.success;
            sb += it->second;
          }
        if (pairs.empty()) continue;
        const int64_t n = static_cast<int64_t>(pairs.size());
        compare(t, s.name, a, b, pairs, sa, sb, ia->second.rollouts() - n, ib->second.rollouts() - n);
        all_tasks.insert(all_tasks.end(), pairs.begin(), pairs.end());
        all_sa += sa;
        all_sb += sb;
        all_ua += ia->second.rollouts() - n;
        all_ub += ib->second.rollouts() - n;
        ++tasks_with_pairs;
      }
      // The tasks pooled, each kept as a stratum (docs/study.md, "Statistics").
      if (tasks_with_pairs > 1)
        compare("all " + std::to_string(tasks_with_pairs) + " tasks", s.name, a, b, all_tasks, all_sa, all_sb, all_ua, all_ub);
    }

  json jtrain = json::array();
  if (!training.empty()) {
    md << "\n## Training (mean +- std over training seeds)\n\n"
       << "From each policy's policy.ckpt.jsonl (docs/policy.md, \"Diagnostics\"), over the epochs with GAP on (the "
          "first gap.active_fraction of training, the same epochs for every method): adam proprio hi / lo = the part of "
          "the proprioception chunk's Adam step due to the transition samples (reference rho > 0.5) / the others, and "
          "their ratio; grad proprio = the unadjusted BC gradient norms. Val loss: the last epoch's.\n\n"
       << "| task | method | val loss | adam proprio hi / lo | hi / lo | grad proprio hi | grad proprio lo | training s |\n"
       << "| --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for (const auto& t : g.tasks)
      for (const auto& m : g.methods) {
        auto it = training.find({t, m.name});
        if (it == training.end()) continue;
        auto& v = it->second;
        md << "| " << t << " | " << m.name << " | " << mean_std_text(v["val_loss"], 4) << " | "
           << mean_std_text(v["adam_proprio_hi"], 4) << " / " << mean_std_text(v["adam_proprio_lo"], 4) << " | "
           << mean_std_text(v["adam_proprio_hi_over_lo"], 2) << " | " << mean_std_text(v["grad_proprio_hi"], 3) << " | "
           << mean_std_text(v["grad_proprio_lo"], 3) << " | " << mean_std_text(v["wall_s"], 0) << " |\n";
        json row = {{"task", t}, {"method", m.name}};
        for (const auto& [k, xs] : v) {
          std::vector<double> finite;
          for (double x : xs)
            if (std::isfinite(x)) finite.push_back(x);
          row[k] = {{"per_seed", finite}, {"mean", finite.empty() ? json(nullptr) : json(mean(finite))},
                    {"std", finite.empty() ? json(nullptr) : json(sample_std(finite))}};
        }
        jtrain.push_back(row);
      }
  }

  json jmech = json::array();
  if (!mechanism.empty()) {
    md << "\n## Mechanism (offline on the task's dataset; mean +- std over training seeds)\n\n"
       << "Follows image: the median over (episode pair, t) of how far the chunk's last step follows the swapped-in camera "
          "stream's episode rather than the state's (1 = the image, 0 = the state; action frame; gap-eval reliance), overall, "
          "at transitions (rho > 0.5) and in steady phases. Tool-down: the chunk's move when theta is set to tool-down, over "
          "its natural error. Probe: validation MSE of a linear head on the frozen z_v / z_s, next to predicting the mean "
          "and the policy itself (gap-eval probe).\n\n"
       << "| task | method | follows image: all | transition | steady | tool-down (x error) | probe z_v | probe z_s | mean | policy |\n"
       << "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for (const auto& t : g.tasks)
      for (const auto& m : g.methods) {
        auto it = mechanism.find({t, m.name});
        if (it == mechanism.end()) continue;
        auto& v = it->second;
        md << "| " << t << " | " << m.name;
        for (const char* k : {"follows_image_all", "follows_image_transition", "follows_image_steady", "tool_down_ratio"})
          md << " | " << mean_std_text(v[k], 2);
        for (const char* k : {"probe_zv_val_mse", "probe_zs_val_mse", "mean_baseline_val_mse", "policy_val_mse"})
          md << " | " << mean_std_text(v[k], 4);
        md << " |\n";
        json row = {{"task", t}, {"method", m.name}};
        for (const auto& [k, xs] : v) {
          std::vector<double> finite;
          for (double x : xs)
            if (std::isfinite(x)) finite.push_back(x);
          row[k] = {{"per_seed", finite}, {"mean", finite.empty() ? json(nullptr) : json(mean(finite))},
                    {"std", finite.empty() ? json(nullptr) : json(sample_std(finite))}};
        }
        jmech.push_back(row);
      }
  }

  json jcost = json::object();
  md << "\n## Compute\n\n| stage | cells finished | wall s | children CPU-s | runner overhead s | overhead, worst cell |\n"
     << "| --- | --- | --- | --- | --- | --- |\n";
  for (const char* st : {"data", "train", "eval", "analysis"}) {
    if (std::string(st) == "analysis" && cost.count(st) == 0) continue;
    const StageCost& sc = cost[st];
    jcost[st] = {{"cells", sc.cells}, {"wall_s", sc.wall}, {"children_cpu_s", sc.cpu}, {"runner_overhead_s", sc.overhead},
                 {"runner_overhead_max_fraction", sc.max_fraction}};
    md << "| " << st << " | " << sc.cells << " | " << fixed(sc.wall, 1) << " | " << fixed(sc.cpu, 1) << " | "
       << fixed(sc.overhead, 3) << " | " << fixed(100 * sc.max_fraction, 2) << "% |\n";
  }

  // gap-study run's own time around the cells (runs.jsonl, one line per invocation).
  json jruns = json::array();
  double setup = 0, gathering = 0;
  {
    std::ifstream in(out_dir + "/runs.jsonl");
    std::string line;
    while (std::getline(in, line)) {
      try {
        const json r = json::parse(line);
        setup += r.value("setup_s", 0.0);
        gathering += r.value("gather_s", 0.0);
        jruns.push_back(r);
      } catch (const json::exception&) {
        // A line cut short by a kill: skip it.
      }
    }
  }
  jcost["runs"] = jruns;
  if (!jruns.empty())
    md << "\n`gap-study run` invocations: " << jruns.size() << "; outside the cells they spent " << fixed(setup, 3)
       << " s planning and checking finished cells and " << fixed(gathering, 3) << " s gathering.\n";

  sum.study_json = out_dir + "/study.json";
  sum.table_md = out_dir + "/study.md";
  sum.plot_png = out_dir + "/study.png";
  const json study = {{"name", g.name}, {"grid", out_dir + "/grid.toml"}, {"cells_total", sum.cells},
                      {"cells_done", sum.cells_done}, {"cells", jcells}, {"table", jtable}, {"comparisons", jcmp},
                      {"training", jtrain}, {"mechanism", jmech}, {"compute", jcost}};
  gap::write_file_atomic(sum.study_json, study.dump(2) + "\n");
  sum.markdown = md.str();
  gap::write_file_atomic(sum.table_md, sum.markdown);
  draw_plot(g, table, sum.plot_png);
  return sum;
}

}  // namespace gap::study
