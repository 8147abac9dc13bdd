// Reading and checking a study grid (grid.hpp, docs/study.md).
#include "gap/study/grid.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>

#include "gap/common/config.hpp"

namespace gap::study {
namespace {

const std::vector<std::string> kMethods = {"vision", "concat", "gap", "mask", "aux"};
const std::vector<std::string> kPlacements = {"id", "ood"};
const std::vector<std::string> kPerturbations = {"", "table-color", "object-color", "lighting"};

std::string join(const std::vector<std::string>& items) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? " | " : "") + (items[i].empty() ? "\"\"" : items[i]);
  return out;
}

/// Names become directory names and table labels: keep them plain.
bool plain_name(const std::string& s) {
  if (s.empty() || s == "." || s == ".." || s.size() > 64) return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-' || c == '.';
  });
}

class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw ConfigError(source_, key, what);
  }

  /// Every key of `t` must be in `allowed`: a typo is an error, not a silent default.
  void only_keys(const toml::table& t, const std::string& prefix, const std::vector<std::string>& allowed) const {
    for (const auto& [k, v] : t) {
      (void)v;
      const std::string key(k.str());
      if (std::find(allowed.begin(), allowed.end(), key) == allowed.end()) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        fail(prefix + key, "unknown key (allowed here: " + list + ")");
      }
    }
  }

  const toml::table* table(const toml::table& t, const std::string& key, const std::string& prefix) const {
    const toml::node* n = t.get(key);
    if (n == nullptr) return nullptr;
    if (!n->is_table()) fail(prefix + key, "expected a table");
    return n->as_table();
  }

  void string(const toml::table& t, const std::string& key, const std::string& prefix, std::string* out,
              const std::vector<std::string>& choices = {}) const {
    const toml::node* n = t.get(key);
    if (n == nullptr) return;
    auto v = n->value_exact<std::string>();
    if (!v) fail(prefix + key, "wrong type: expected a string");
    if (!choices.empty() && std::find(choices.begin(), choices.end(), *v) == choices.end())
      fail(prefix + key, "value \"" + *v + "\" not one of " + join(choices));
    *out = *v;
  }

  void integer(const toml::table& t, const std::string& key, const std::string& prefix, int64_t* out, int64_t min,
               int64_t max) const {
    const toml::node* n = t.get(key);
    if (n == nullptr) return;
    auto v = n->value_exact<int64_t>();
    if (!v) fail(prefix + key, "wrong type: expected an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    if (*v < min || *v > max)
      fail(prefix + key, "value " + std::to_string(*v) + " out of range [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    *out = *v;
  }

  void boolean(const toml::table& t, const std::string& key, const std::string& prefix, bool* out) const {
    const toml::node* n = t.get(key);
    if (n == nullptr) return;
    auto v = n->value_exact<bool>();
    if (!v) fail(prefix + key, "wrong type: expected true or false");
    *out = *v;
  }

  void strings(const toml::table& t, const std::string& key, const std::string& prefix,
               std::vector<std::string>* out) const {
    const toml::node* n = t.get(key);
    if (n == nullptr) return;
    *out = strings_of(*n, prefix + key);
  }

  std::vector<std::string> strings_of(const toml::node& n, const std::string& key) const {
    const toml::array* a = n.as_array();
    if (a == nullptr) fail(key, "wrong type: expected an array of strings");
    std::vector<std::string> v;
    for (size_t i = 0; i < a->size(); ++i) {
      auto s = (*a)[i].value_exact<std::string>();
      if (!s) fail(key, "element " + std::to_string(i) + " is not a string");
      v.push_back(*s);
    }
    return v;
  }

 private:
  std::string source_;
};

void read_methods(const Reader& r, const toml::node& n, Grid* g) {
  const toml::array* a = n.as_array();
  if (a == nullptr) r.fail("study.methods", "wrong type: expected an array of method names or {name, method, args} tables");
  for (size_t i = 0; i < a->size(); ++i) {
    const std::string key = "study.methods[" + std::to_string(i) + "]";
    const toml::node& el = (*a)[i];
    MethodSpec m;
    if (auto s = el.value_exact<std::string>()) {
      m.name = m.method = *s;
    } else if (const toml::table* t = el.as_table()) {
      r.only_keys(*t, key + ".", {"name", "method", "args"});
      r.string(*t, "method", key + ".", &m.method);
      r.string(*t, "name", key + ".", &m.name);
      r.strings(*t, "args", key + ".", &m.args);
      if (m.method.empty()) r.fail(key + ".method", "missing (one of " + join(kMethods) + ")");
      if (m.name.empty()) m.name = m.method;
    } else {
      r.fail(key, "expected a method name or a {name, method, args} table");
    }
    if (std::find(kMethods.begin(), kMethods.end(), m.method) == kMethods.end())
      r.fail(key, "method \"" + m.method + "\" not one of " + join(kMethods));
    if (!plain_name(m.name)) r.fail(key, "name \"" + m.name + "\" must be 1-64 of [A-Za-z0-9_.-]");
    g->methods.push_back(m);
  }
}

void read_settings(const Reader& r, const toml::node& n, Grid* g) {
  const toml::array* a = n.as_array();
  if (a == nullptr) r.fail("setting", "wrong type: expected [[setting]] tables");
  for (size_t i = 0; i < a->size(); ++i) {
    const std::string key = "setting[" + std::to_string(i) + "]";
    const toml::table* t = (*a)[i].as_table();
    if (t == nullptr) r.fail(key, "expected a table {name, placement, perturbation}");
    r.only_keys(*t, key + ".", {"name", "placement", "perturbation"});
    EvalSetting s;
    s.placement = "id";
    r.string(*t, "placement", key + ".", &s.placement, kPlacements);
    r.string(*t, "perturbation", key + ".", &s.perturbation, kPerturbations);
    r.string(*t, "name", key + ".", &s.name);
    if (s.name.empty()) s.name = s.placement + (s.perturbation.empty() ? "" : "-" + s.perturbation);
    if (!plain_name(s.name)) r.fail(key + ".name", "\"" + s.name + "\" must be 1-64 of [A-Za-z0-9_.-]");
    g->settings.push_back(s);
  }
}

template <class T, class Name>
void unique(const Reader& r, const std::vector<T>& items, const std::string& key, Name name) {
  std::set<std::string> seen;
  for (const auto& it : items)
    if (!seen.insert(name(it)).second) r.fail(key, "\"" + name(it) + "\" appears twice");
}

Grid read(const toml::table& root, const std::string& source) {
  Reader r(source);
  Grid g;
  g.source = source;
  r.only_keys(root, "", {"study", "setting", "collect", "dataset", "phases", "train", "eval", "analysis", "stats"});
  const toml::table* study = r.table(root, "study", "");
  if (study == nullptr) r.fail("study", "missing table [study] (tasks, methods, train_seeds)");
  r.only_keys(*study, "study.", {"name", "tasks", "methods", "train_seeds", "bin_dir"});
  r.string(*study, "name", "study.", &g.name);
  if (!plain_name(g.name)) r.fail("study.name", "\"" + g.name + "\" must be 1-64 of [A-Za-z0-9_.-]");
  r.string(*study, "bin_dir", "study.", &g.bin_dir);
  r.strings(*study, "tasks", "study.", &g.tasks);
  if (g.tasks.empty()) r.fail("study.tasks", "missing or empty: at least one task (gap-sim --list-tasks)");
  for (const auto& t : g.tasks)
    if (!plain_name(t)) r.fail("study.tasks", "task \"" + t + "\" must be 1-64 of [A-Za-z0-9_.-]");
  unique(r, g.tasks, "study.tasks", [](const std::string& s) { return s; });
  if (const toml::node* m = study->get("methods")) read_methods(r, *m, &g);
  if (g.methods.empty()) r.fail("study.methods", "missing or empty: at least one of " + join(kMethods));
  unique(r, g.methods, "study.methods", [](const MethodSpec& m) { return m.name; });
  if (const toml::node* s = study->get("train_seeds")) {
    const toml::array* a = s->as_array();
    if (a == nullptr) r.fail("study.train_seeds", "wrong type: expected an array of integers >= 0");
    for (size_t i = 0; i < a->size(); ++i) {
      auto v = (*a)[i].value_exact<int64_t>();
      if (!v || *v < 0) r.fail("study.train_seeds", "element " + std::to_string(i) + " is not an integer >= 0");
      g.train_seeds.push_back(*v);
    }
  }
  if (g.train_seeds.empty()) r.fail("study.train_seeds", "missing or empty: at least one training seed");
  unique(r, g.train_seeds, "study.train_seeds", [](int64_t s) { return std::to_string(s); });

  if (const toml::node* s = root.get("setting")) read_settings(r, *s, &g);
  if (g.settings.empty()) g.settings = {{"id", "id", ""}, {"ood", "ood", ""}};
  unique(r, g.settings, "setting", [](const EvalSetting& s) { return s.name; });

  if (const toml::table* t = r.table(root, "collect", "")) {
    r.only_keys(*t, "collect.", {"episodes", "seed", "args"});
    r.integer(*t, "episodes", "collect.", &g.collect.episodes, 1, 1000000);
    r.integer(*t, "seed", "collect.", &g.collect.seed, 0, 4611686018427387903LL);
    r.strings(*t, "args", "collect.", &g.collect.args);
  }
  if (const toml::table* t = r.table(root, "dataset", "")) {
    r.only_keys(*t, "dataset.", {"args"});
    r.strings(*t, "args", "dataset.", &g.dataset_args);
  }
  if (const toml::table* t = r.table(root, "phases", "")) {
    r.only_keys(*t, "phases.", {"args"});
    r.strings(*t, "args", "phases.", &g.phases_args);
  }
  if (const toml::table* t = r.table(root, "train", "")) {
    r.only_keys(*t, "train.", {"epochs", "batch", "preset", "threads", "args"});
    r.integer(*t, "epochs", "train.", &g.train.epochs, 1, 1000000);
    r.integer(*t, "batch", "train.", &g.train.batch, 1, 1000000);
    r.string(*t, "preset", "train.", &g.train.preset, {"cpu-small", "paper"});
    r.integer(*t, "threads", "train.", &g.train.threads, 0, 1024);
    r.strings(*t, "args", "train.", &g.train.args);
  }
  if (const toml::table* t = r.table(root, "eval", "")) {
    r.only_keys(*t, "eval.", {"rollouts", "seeds", "seed_base", "args"});
    r.integer(*t, "rollouts", "eval.", &g.eval.rollouts, 1, 100000);
    r.integer(*t, "seeds", "eval.", &g.eval.seeds, 1, 1000);
    r.integer(*t, "seed_base", "eval.", &g.eval.seed_base, 0, 4611686018427387903LL);
    r.strings(*t, "args", "eval.", &g.eval.args);
  }
  if (const toml::table* t = r.table(root, "analysis", "")) {
    r.only_keys(*t, "analysis.", {"reliance", "reliance_args", "probe", "probe_args"});
    r.boolean(*t, "reliance", "analysis.", &g.analysis.reliance);
    r.strings(*t, "reliance_args", "analysis.", &g.analysis.reliance_args);
    r.boolean(*t, "probe", "analysis.", &g.analysis.probe);
    r.strings(*t, "probe_args", "analysis.", &g.analysis.probe_args);
  }
  // gap-eval's placement seed is seed_base + 1000 * eval seed + episode (evaluator.cpp), the
  // demonstrations' collect.seed + episode: keep the rollouts distinct from each other and
  // from every demonstration's placement.
  if (g.eval.seeds > 1 && g.eval.rollouts > 1000)
    r.fail("eval.rollouts", "at most 1000 with eval.seeds > 1 (gap-eval's placement seeds of two eval seeds would overlap)");
  const int64_t eval_first = g.eval.seed_base, eval_last = g.eval.seed_base + 1000 * (g.eval.seeds - 1) + g.eval.rollouts - 1;
  const int64_t demo_first = g.collect.seed, demo_last = g.collect.seed + g.collect.episodes - 1;
  if (eval_first <= demo_last && demo_first <= eval_last)
    r.fail("eval.seed_base", "evaluation placement seeds " + std::to_string(eval_first) + ".." + std::to_string(eval_last) +
                                 " overlap the demonstrations' " + std::to_string(demo_first) + ".." + std::to_string(demo_last) +
                                 " (collect.seed, collect.episodes): the policies would be evaluated on training placements");
  bool comparisons_given = false;
  if (const toml::table* t = r.table(root, "stats", "")) {
    r.only_keys(*t, "stats.", {"comparisons", "bootstrap_samples", "bootstrap_seed"});
    r.integer(*t, "bootstrap_samples", "stats.", &g.stats.bootstrap_samples, 100, 10000000);
    r.integer(*t, "bootstrap_seed", "stats.", &g.stats.bootstrap_seed, 0, 4611686018427387903LL);
    if (const toml::node* c = t->get("comparisons")) {
      comparisons_given = true;
      const toml::array* a = c->as_array();
      if (a == nullptr) r.fail("stats.comparisons", "wrong type: expected an array of [a, b] method-name pairs");
      for (size_t i = 0; i < a->size(); ++i) {
        const std::string key = "stats.comparisons[" + std::to_string(i) + "]";
        const std::vector<std::string> pair = r.strings_of((*a)[i], key);
        if (pair.size() != 2 || pair[0] == pair[1]) r.fail(key, "expected two different method names [a, b] (a - b)");
        for (const auto& name : pair)
          if (std::none_of(g.methods.begin(), g.methods.end(), [&](const MethodSpec& m) { return m.name == name; }))
            r.fail(key, "\"" + name + "\" is not a name in study.methods");
        g.stats.comparisons.emplace_back(pair[0], pair[1]);
      }
    }
  }
  if (!comparisons_given) {
    auto has = [&](const std::string& n) {
      return std::any_of(g.methods.begin(), g.methods.end(), [&](const MethodSpec& m) { return m.name == n; });
    };
    for (const char* b : {"concat", "vision"})
      if (has("gap") && has(b)) g.stats.comparisons.emplace_back("gap", b);
  }
  return g;
}

std::string parse_error_text(const toml::parse_error& err) {
  std::ostringstream os;
  os << "not valid TOML: line " << err.source().begin.line << ", column " << err.source().begin.column << ": "
     << err.description();
  return os.str();
}

}  // namespace

Grid parse_grid(const std::string& toml_text, const std::string& source) {
  toml::table root;
  try {
    root = toml::parse(toml_text, source);
  } catch (const toml::parse_error& err) {
    throw ConfigError(source, "", parse_error_text(err));
  }
  return read(root, source);
}

Grid load_grid(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw ConfigError(path, "", "cannot read grid file (missing or not a file)");
  toml::table root;
  try {
    root = toml::parse_file(path);
  } catch (const toml::parse_error& err) {
    throw ConfigError(path, "", parse_error_text(err));
  }
  return read(root, path);
}

}  // namespace gap::study
