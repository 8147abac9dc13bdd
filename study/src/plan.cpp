// Cells and their command lines (plan.hpp). The commands are tools/demo.sh's, one cell each.
#include "gap/study/plan.hpp"

#include <algorithm>
#include <map>
#include <stdexcept>

#include "gap/common/config.hpp"

namespace gap::study {

const char* stage_name(Stage s) noexcept {
  switch (s) {
    case Stage::kData: return "data";
    case Stage::kTrain: return "train";
    case Stage::kEval: return "eval";
    case Stage::kAnalysis: return "analysis";
  }
  return "?";
}

std::vector<Cell> plan_cells(const Grid& grid) {
  std::vector<Cell> cells;
  std::map<std::string, size_t> data_of, train_of;
  for (const auto& task : grid.tasks) {
    Cell c;
    c.index = cells.size();
    c.stage = Stage::kData;
    c.task = task;
    c.id = "data/" + task;
    data_of[task] = c.index;
    cells.push_back(c);
  }
  for (const auto& task : grid.tasks)
    for (const auto& m : grid.methods)
      for (int64_t seed : grid.train_seeds) {
        Cell c;
        c.index = cells.size();
        c.stage = Stage::kTrain;
        c.task = task;
        c.method = m.name;
        c.train_seed = seed;
        c.id = "train/" + task + "/" + m.name + "/seed" + std::to_string(seed);
        c.deps = {data_of[task]};
        train_of[c.id] = c.index;
        cells.push_back(c);
      }
  for (const auto& task : grid.tasks)
    for (const auto& m : grid.methods)
      for (int64_t seed : grid.train_seeds)
        for (const auto& s : grid.settings) {
          Cell c;
          c.index = cells.size();
          c.stage = Stage::kEval;
          c.task = task;
          c.method = m.name;
          c.train_seed = seed;
          c.setting = s.name;
          const std::string train_id = "train/" + task + "/" + m.name + "/seed" + std::to_string(seed);
          c.id = "eval/" + task + "/" + m.name + "/seed" + std::to_string(seed) + "/" + s.name;
          c.deps = {train_of[train_id]};
          cells.push_back(c);
        }
  std::vector<std::string> kinds;
  if (grid.analysis.reliance) kinds.push_back("reliance");
  if (grid.analysis.probe) kinds.push_back("probe");
  for (const auto& task : grid.tasks)
    for (const auto& m : grid.methods)
      for (int64_t seed : grid.train_seeds)
        for (const auto& kind : kinds) {
          Cell c;
          c.index = cells.size();
          c.stage = Stage::kAnalysis;
          c.task = task;
          c.method = m.name;
          c.train_seed = seed;
          c.analysis = kind;
          const std::string train_id = "train/" + task + "/" + m.name + "/seed" + std::to_string(seed);
          c.id = "analysis/" + task + "/" + m.name + "/seed" + std::to_string(seed) + "/" + kind;
          c.deps = {train_of[train_id]};  // the dataset too, through the train cell's own dependency
          cells.push_back(c);
        }
  return cells;
}

std::string cell_dir(const std::string& out_dir, const Cell& cell) { return out_dir + "/" + cell.id; }

std::string cell_product(const Cell& cell) {
  switch (cell.stage) {
    case Stage::kData: return "dataset/phase_model.bin";
    case Stage::kTrain: return "policy.ckpt";
    case Stage::kEval: return "results.json";
    case Stage::kAnalysis: return cell.analysis + ".json";
  }
  return "";
}

RunOrder parse_run_order(const std::string& name) {
  if (name == "plan") return RunOrder::kPlan;
  if (name == "seed") return RunOrder::kSeed;
  throw gap::ConfigError("--order", "", "\"" + name + "\" not one of plan | seed");
}

std::vector<size_t> run_order(const std::vector<Cell>& cells, RunOrder order) {
  std::vector<size_t> idx(cells.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  if (order == RunOrder::kSeed)
    std::stable_sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return cells[a].train_seed < cells[b].train_seed; });
  return idx;
}

long find_cell(const std::vector<Cell>& cells, const std::string& id) {
  for (const auto& c : cells)
    if (c.id == id) return static_cast<long>(c.index);
  return -1;
}

namespace {

void append(std::vector<std::string>* v, const std::vector<std::string>& more) { v->insert(v->end(), more.begin(), more.end()); }

const MethodSpec& method_of(const Grid& g, const std::string& name) {
  for (const auto& m : g.methods)
    if (m.name == name) return m;
  throw std::logic_error("no method " + name);
}

const EvalSetting& setting_of(const Grid& g, const std::string& name) {
  for (const auto& s : g.settings)
    if (s.name == name) return s;
  throw std::logic_error("no setting " + name);
}

}  // namespace

std::vector<Command> cell_commands(const Grid& g, const Cell& c, const std::string& out, const std::string& bin) {
  const std::string dir = cell_dir(out, c);
  const std::string data = out + "/data/" + c.task;
  std::vector<Command> cmds;
  switch (c.stage) {
    case Stage::kData: {
      Command collect{"collect", {bin + "/gap-collect", "--task", c.task, "--episodes", std::to_string(g.collect.episodes),
                                  "--out", dir + "/demos", "--seed", std::to_string(g.collect.seed)}};
      append(&collect.argv, g.collect.args);
      Command dataset{"dataset", {bin + "/gap-train", "dataset", "--logs", dir + "/demos", "--out", dir + "/dataset", "--no-progress"}};
      append(&dataset.argv, g.dataset_args);
      Command phases{"phases", {bin + "/gap-train", "phases", "--data", dir + "/dataset", "--plot", "0"}};
      append(&phases.argv, g.phases_args);
      cmds = {collect, dataset, phases};
      break;
    }
    case Stage::kTrain: {
      const MethodSpec& m = method_of(g, c.method);
      Command train{"train", {bin + "/gap-train", "policy", "--data", data + "/dataset", "--method", m.method,
                              "--preset", g.train.preset, "--epochs", std::to_string(g.train.epochs), "--batch",
                              std::to_string(g.train.batch), "--seed", std::to_string(c.train_seed), "--out",
                              dir + "/policy.ckpt", "--phase-model", data + "/dataset/phase_model.bin", "--no-progress"}};
      if (g.train.threads > 0) append(&train.argv, {"--threads", std::to_string(g.train.threads)});
      append(&train.argv, g.train.args);
      append(&train.argv, m.args);  // the method's own flags last: they win
      cmds = {train};
      break;
    }
    case Stage::kEval: {
      const EvalSetting& s = setting_of(g, c.setting);
      const std::string policy =
          out + "/train/" + c.task + "/" + c.method + "/seed" + std::to_string(c.train_seed) + "/policy.ckpt";
      Command eval{"eval", {bin + "/gap-eval", "--policy", policy, "--task", c.task, "--episodes",
                            std::to_string(g.eval.rollouts), "--seeds", std::to_string(g.eval.seeds), "--seed-base",
                            std::to_string(g.eval.seed_base), "--placement", s.placement, "--out", dir}};
      if (!s.perturbation.empty()) append(&eval.argv, {"--perturb", s.perturbation});
      append(&eval.argv, g.eval.args);
      cmds = {eval};
      break;
    }
    case Stage::kAnalysis: {
      const std::string policy =
          out + "/train/" + c.task + "/" + c.method + "/seed" + std::to_string(c.train_seed) + "/policy.ckpt";
      Command a{c.analysis, {bin + "/gap-eval", c.analysis, "--policy", policy, "--data", data + "/dataset", "--out", dir}};
      append(&a.argv, c.analysis == "reliance" ? g.analysis.reliance_args : g.analysis.probe_args);
      cmds = {a};
      break;
    }
  }
  return cmds;
}

std::vector<std::vector<std::string>> cell_signature(const std::vector<Command>& commands, const std::string& out,
                                                     const std::string& bin) {
  auto rewrite = [](std::string s, const std::string& from, const std::string& to) {
    if (from.empty()) return s;
    for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size()))
      s.replace(at, from.size(), to);
    return s;
  };
  std::vector<std::vector<std::string>> sig;
  for (const auto& c : commands) {
    std::vector<std::string> line;
    for (const auto& a : c.argv) line.push_back(rewrite(rewrite(a, out, "$OUT"), bin, "$BIN"));
    sig.push_back(line);
  }
  return sig;
}

}  // namespace gap::study
