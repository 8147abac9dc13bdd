// gap-train-probe: linear probing of a policy's visual features z_v (docs/policy.md, "Linear
// probe"). The vision chunk is frozen; a ridge regression from z_v to the tool position, the task
// object's position (SIM_TASK in the episodes' source logs) and the expert phase is fitted on the
// dataset's train split and scored on its val split. Prints one JSON object. Exit codes: 0 ok,
// 1 failure, 2 usage error.
#include <cstdio>

#include <CLI/CLI.hpp>

#include "gap/common/app.hpp"
#include "gap/trainer_policy/probe.hpp"

int main(int argc, char** argv) {
  using namespace gap::trainer_policy;
  CLI::App app{"Linear probe of a policy's visual features z_v: ridge regression to the tool position, the "
               "object position and the expert phase; R^2 on the validation split as JSON",
               "gap-train-probe"};
  ProbeOptions o;
  app.add_option("--policy", o.policy, "checkpoint (gap-train-policy --out)")->required()->check(CLI::ExistingFile);
  app.add_option("--data", o.data, "dataset (gap-train dataset) the policy can read")->required();
  app.add_option("--fit-split", o.fit_split, "split the ridge is fitted on")->capture_default_str();
  app.add_option("--eval-split", o.eval_split, "split R^2 is reported on")->capture_default_str();
  app.add_option("--ridge", o.ridge, "ridge alpha per sample, on standardised features")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  app.add_option("--logs-dir", o.logs_dir, "directory of the episodes' source logs if they moved");
  app.add_option("--threads", o.threads, "intra-op threads (0: default)")->check(CLI::Range(0, 1024))->capture_default_str();
  app.add_option("--batch", o.batch, "samples per forward pass")->check(CLI::Range(1, 65536))->capture_default_str();
  app.add_option("--max-samples", o.max_samples, "per split, evenly spaced (0: all)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40))
      ->capture_default_str();
  return gap::run_main(app, argc, argv, [&]() -> int {
    gap::require_directory("--data", o.data, "manifest.json");  // missing: exit 2; corrupt: exit 1
    if (!o.logs_dir.empty()) gap::require_directory("--logs-dir", o.logs_dir);
    std::printf("%s\n", run_probe(o).c_str());
    return 0;
  });
}
