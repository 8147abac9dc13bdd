// gap-study: the study runner (docs/study.md). One library call per subcommand.
#include <unistd.h>

#include <filesystem>
#include <iostream>

#include "gap/common/app.hpp"
#include "gap/study/gather.hpp"
#include "gap/study/grid.hpp"
#include "gap/study/plan.hpp"
#include "gap/study/runner.hpp"
#include "gap/study/slurm.hpp"

namespace {
namespace fs = std::filesystem;
using namespace gap::study;

struct Args {
  std::string grid, out, bin, stage, id, partition, time, account, order = "plan";
  std::vector<std::string> sbatch_extra;
  int jobs = 1, index = -1, cpus = 2, max_parallel = 0;
  bool keep_going = false, quiet = false, indices = false, pending = false, submit = false;
};

RunOptions run_options(const Args& a, const Grid& g) {
  RunOptions o;
  o.out_dir = fs::absolute(a.out).lexically_normal().string();
  o.bin_dir = resolve_bin_dir(g, a.bin);
  // A --bin that is not there is a usage error now, not 19 failed cells later.
  const std::string opt = a.bin.empty() ? "study.bin_dir" : "--bin";
  gap::require_directory(opt, o.bin_dir);
  for (const char* exe : {"gap-collect", "gap-train", "gap-eval"}) gap::require_executable(opt, o.bin_dir + "/" + exe);
  o.jobs = a.jobs;
  o.keep_going = a.keep_going;
  o.quiet = a.quiet;
  o.order = parse_run_order(a.order);
  return o;
}

int plan(const Args& a) {
  const Grid g = load_grid(a.grid);
  const RunOptions o = run_options(a, g);
  const auto cells = plan_cells(g);
  if (!a.stage.empty() && a.stage != "data" && a.stage != "train" && a.stage != "eval")
    throw gap::ConfigError("--stage", "", "\"" + a.stage + "\" not one of data | train | eval");
  if (!a.indices) write_plan(g, cells, o);
  std::string sep;
  for (const auto& c : cells) {
    if (!a.stage.empty() && a.stage != stage_name(c.stage)) continue;
    if (a.pending && cell_done(o.out_dir, c)) continue;
    if (a.indices) {
      std::cout << sep << c.index;
      sep = " ";
      continue;
    }
    std::cout << c.index << "\t" << (cell_done(o.out_dir, c) ? "done" : "todo") << "\t" << c.id;
    for (size_t d : c.deps) std::cout << "\t<- " << d;
    std::cout << "\n";
  }
  if (a.indices) std::cout << "\n";
  else std::cout << "wrote " << o.out_dir << "/plan.json and grid.toml\n";
  return 0;
}

int cell(const Args& a) {
  const Grid g = load_grid(a.grid);
  const RunOptions o = run_options(a, g);
  const auto cells = plan_cells(g);
  long index = a.index;
  if (!a.id.empty()) index = find_cell(cells, a.id);
  if (index < 0) throw gap::ConfigError(a.id.empty() ? "--index" : "--id", "", "give --index I or --id ID of a cell (gap-study plan)");
  const CellOutcome r = run_cell(g, cells, static_cast<size_t>(index), o);
  (r.result == CellResult::kFailed ? std::cerr : std::cout) << r.message << "\n";
  return r.result == CellResult::kFailed ? 1 : 0;
}

int sbatch(const Args& a) {
  const Grid g = load_grid(a.grid);
  const RunOptions o = run_options(a, g);
  SbatchOptions s;
  s.gap_study = fs::read_symlink("/proc/self/exe").string();
  s.partition = a.partition;
  s.time = a.time;
  s.account = a.account;
  s.cpus_per_task = a.cpus;
  s.max_parallel = a.max_parallel;
  s.extra = a.sbatch_extra;
  const SbatchFiles f = write_sbatch(g, plan_cells(g), o, s);
  for (const auto& p : f.scripts) std::cout << "wrote " << p << "\n";
  std::cout << "wrote " << f.submit << (a.submit ? "; submitting\n" : " (run it to submit, or pass --submit)\n") << std::flush;
  if (!a.submit) return 0;
  execl("/bin/bash", "bash", f.submit.c_str(), static_cast<char*>(nullptr));
  throw std::runtime_error("cannot run bash " + f.submit);
}

void grid_and_out(CLI::App* sub, Args& a) {
  sub->add_option("grid", a.grid, "The grid (TOML, docs/study.md; config/study.toml)")->required();
  sub->add_option("--out", a.out, "The study directory (shared by every cell)")->required();
  sub->add_option("--bin", a.bin, "Directory of gap-collect, gap-train, gap-eval (default: study.bin_dir, else gap-study's)");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "gap-study: a grid of tasks x methods x training seeds x evaluation settings as independent cells in one "
      "directory (data: gap-collect + gap-train dataset + phases per task; train: gap-train policy per method and seed; "
      "eval: gap-eval per policy and setting). A finished cell (done.json) is never recomputed; run again to continue. "
      "Locally (run -j N), one cell per job (cell --index: Slurm arrays, GNU parallel), or Slurm (sbatch). "
      "gather writes study.json, study.md (mean +- std over seeds, Wilson intervals, paired bootstrap differences, "
      "rollouts needed) and study.png. docs/study.md"};
  app.require_subcommand(1);
  Args a;
  CLI::App* run = app.add_subcommand("run", "Run every unfinished cell here, in dependency order, then gather");
  grid_and_out(run, a);
  run->add_option("-j,--jobs", a.jobs, "Cells at once")->check(CLI::Range(1, 256));
  run->add_flag("--keep-going", a.keep_going, "After a failure, still run the cells that do not depend on it");
  run->add_flag("--quiet", a.quiet, "Print only failures");
  run->add_option("--order", a.order,
                  "plan: every training before the first evaluation | seed: training seed by training seed, so a study "
                  "cut short has whole seeds of every method")
      ->check(CLI::IsMember({"plan", "seed"}));
  CLI::App* pl = app.add_subcommand("plan", "Print the cells (index, done/todo, id, dependencies); write DIR/plan.json and DIR/grid.toml");
  grid_and_out(pl, a);
  pl->add_option("--stage", a.stage, "Only this stage: data | train | eval");
  pl->add_flag("--indices", a.indices, "Print only the indices, space-separated (for GNU parallel); writes nothing");
  pl->add_flag("--pending", a.pending, "Only unfinished cells");
  CLI::App* ce = app.add_subcommand("cell", "Run one cell (what a Slurm array task or a GNU parallel job runs); exit 0 if it is finished");
  grid_and_out(ce, a);
  ce->add_option("--index", a.index, "Its index in the plan")->check(CLI::NonNegativeNumber);
  ce->add_option("--id", a.id, "Or its id (e.g. train/pick_place/gap/seed0)");
  CLI::App* sb = app.add_subcommand("sbatch", "Write Slurm array scripts (DIR/slurm/: one array per stage, afterok between them, then gather) and submit.sh");
  grid_and_out(sb, a);
  sb->add_flag("--submit", a.submit, "Also run submit.sh (sbatch)");
  sb->add_option("--partition", a.partition, "#SBATCH --partition");
  sb->add_option("--time", a.time, "#SBATCH --time per array task (e.g. 01:00:00)");
  sb->add_option("--account", a.account, "#SBATCH --account");
  sb->add_option("--cpus-per-task", a.cpus, "#SBATCH --cpus-per-task")->check(CLI::Range(1, 1024));
  sb->add_option("--max-parallel", a.max_parallel, "At most N tasks of an array at once (--array=...%N); 0: no limit")->check(CLI::Range(0, 100000));
  sb->add_option("--sbatch-option", a.sbatch_extra, "One more #SBATCH line, verbatim (repeatable, e.g. --mem=8G)");
  CLI::App* ga = app.add_subcommand("gather", "Write DIR/study.json, study.md and study.png from the finished cells");
  ga->add_option("dir", a.out, "The study directory")->required();
  return gap::run_main(app, argc, argv, [&]() -> int {
    gap::install_stop_signal_handlers();
    if (*run) return run_study(load_grid(a.grid), run_options(a, load_grid(a.grid)));
    if (*pl) return plan(a);
    if (*ce) return cell(a);
    if (*sb) return sbatch(a);
    std::cout << gather(a.out).markdown;
    return 0;
  });
}
