// Slurm array scripts (slurm.hpp).
#include "gap/study/slurm.hpp"

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace gap::study {
namespace fs = std::filesystem;

std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

namespace {

void write_script(const std::string& path, const std::string& text) {
  {
    std::ofstream out(path);
    out << text;
    if (!out) throw std::runtime_error("cannot write " + path);
  }
  chmod(path.c_str(), 0755);
}

std::string header(const Grid& g, const std::string& job, const RunOptions& run, const SbatchOptions& o) {
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "#SBATCH --job-name=" << g.name << "-" << job << "\n"
    << "#SBATCH --cpus-per-task=" << o.cpus_per_task << "\n"
    << "#SBATCH --ntasks=1\n";
  if (!o.partition.empty()) s << "#SBATCH --partition=" << o.partition << "\n";
  if (!o.time.empty()) s << "#SBATCH --time=" << o.time << "\n";
  if (!o.account.empty()) s << "#SBATCH --account=" << o.account << "\n";
  for (const auto& e : o.extra) s << "#SBATCH " << e << "\n";
  (void)run;
  return s.str();
}

}  // namespace

SbatchFiles write_sbatch(const Grid& g, const std::vector<Cell>& cells, const RunOptions& run, const SbatchOptions& o) {
  write_plan(g, cells, run);
  const std::string dir = run.out_dir + "/slurm";
  fs::create_directories(dir + "/logs");
  SbatchFiles files;
  const std::string grid_copy = run.out_dir + "/grid.toml";
  bool with_analysis = false;
  for (Stage stage : {Stage::kData, Stage::kTrain, Stage::kEval, Stage::kAnalysis}) {
    size_t first = cells.size(), count = 0;
    for (const auto& c : cells)
      if (c.stage == stage) {
        first = std::min(first, c.index);
        ++count;
      }
    if (count == 0) continue;  // only the analysis stage can be empty
    with_analysis = with_analysis || stage == Stage::kAnalysis;
    const std::string name = stage_name(stage);
    std::ostringstream s;
    s << header(g, name, run, o) << "#SBATCH --array=0-" << (count - 1);
    if (o.max_parallel > 0) s << "%" << o.max_parallel;
    s << "\n#SBATCH --output=" << dir << "/logs/" << name << "-%A_%a.out\n"
      << "# " << count << " " << name << " cells: plan indices " << first << ".." << (first + count - 1)
      << " (" << run.out_dir << "/plan.json)\n"
      << "set -euo pipefail\n"
      << "export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}\n"
      << ": \"${SLURM_ARRAY_TASK_ID:?run by sbatch --array (or set it to a task id)}\"\n"
      << "exec " << shell_quote(o.gap_study) << " cell " << shell_quote(grid_copy) << " --out " << shell_quote(run.out_dir)
      << " --bin " << shell_quote(run.bin_dir) << " --index $((" << first << " + SLURM_ARRAY_TASK_ID))\n";
    const std::string path = dir + "/" + name + ".sbatch";
    write_script(path, s.str());
    files.scripts.push_back(path);
  }
  {
    std::ostringstream s;
    s << header(g, "gather", run, o) << "#SBATCH --output=" << dir << "/logs/gather-%j.out\n"
      << "set -euo pipefail\n"
      << "exec " << shell_quote(o.gap_study) << " gather " << shell_quote(run.out_dir) << "\n";
    const std::string path = dir + "/gather.sbatch";
    write_script(path, s.str());
    files.scripts.push_back(path);
  }
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "# Submits the study's arrays, each stage after the previous one succeeded (afterok on an\n"
    << "# array waits for all its tasks). Prints the job ids. Resubmitting continues a study:\n"
    << "# finished cells exit 0 at once.\n"
    << "set -euo pipefail\n"
    << "cd " << shell_quote(dir) << "\n"
    << "SBATCH=${SBATCH:-sbatch}\n"
    << "data=$($SBATCH --parsable data.sbatch); data=${data%%;*}\n"
    << "train=$($SBATCH --parsable --dependency=afterok:$data train.sbatch); train=${train%%;*}\n"
    << "eval=$($SBATCH --parsable --dependency=afterok:$train eval.sbatch); eval=${eval%%;*}\n";
  if (with_analysis)
    s << "analysis=$($SBATCH --parsable --dependency=afterok:$train analysis.sbatch); analysis=${analysis%%;*}\n"
      << "gather=$($SBATCH --parsable --dependency=afterok:$eval:$analysis gather.sbatch); gather=${gather%%;*}\n"
      << "echo \"$data $train $eval $analysis $gather\"\n";
  else
    s << "gather=$($SBATCH --parsable --dependency=afterok:$eval gather.sbatch); gather=${gather%%;*}\n"
      << "echo \"$data $train $eval $gather\"\n";
  files.submit = dir + "/submit.sh";
  write_script(files.submit, s.str());
  return files;
}

}  // namespace gap::study
