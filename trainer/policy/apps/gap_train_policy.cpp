// gap-train-policy: behaviour cloning of the vision-proprioception policy (docs/policy.md).
// `gap-train policy ...` takes the same options (both bind them through PolicyOptions,
// trainer/apps/policy_options.hpp) and runs this program with them.
// Configuration: --config config/train.toml, --set key=value ([policy], [policy.gap]; the
// whole file is checked); flags override the file. Exit codes: 0 ok, 1 failure, 2 usage /
// configuration error.
#include <cstdio>
#include <stdexcept>
#include <string>

#include "gap/common/app.hpp"
#include "gap/common/config.hpp"
#include "gap/trainer_policy/train.hpp"
// trainer/apps: gap-train's configuration (train.toml), header-only and torch-free.
#include "../../apps/train_config.hpp"

int main(int argc, char** argv) {
  using namespace gap::trainer_policy;
  CLI::App app{"Train a vision-proprioception policy (methods vision|concat|gap|mask|aux)", "gap-train-policy"};
  gap::trainer::app::ConfigArgs ca;
  gap::trainer::app::add_config_options(app, ca);
  gap::trainer::app::TrainConfig cfg;
  gap::ConfigSchema schema;
  cfg.bind(schema);
  cfg.policy_options->add_flags(app);
  app.footer("Configuration keys (--config FILE, --set key=value; config/train.toml [policy]):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() -> int {
    gap::trainer::app::load_then_flags(app, argc, argv, schema, ca, cfg);
    if (ca.print_config) {
      std::fputs(gap::trainer::app::policy_print_config(schema, cfg).c_str(), stdout);
      return 0;
    }
    TrainOptions& o = cfg.policy;
    // Named inputs that are missing are usage errors (exit 2), before anything is written.
    gap::require_directory("--data", o.data, "manifest.json");
    if (!o.phase_model.empty()) gap::require_file("--phase-model", o.phase_model);
    resolve_model(o);  // the preset's network, --image-size
    TrainSummary s;
    try {
      s = train_policy(o);
    } catch (const std::invalid_argument& e) {  // options that do not fit the data (batch vs ranks, ...)
      throw gap::ConfigError("options", "", e.what());
    }
    if (o.rank == 0) {
      std::printf("{\"epochs_done\":%d,\"steps\":%lld,\"seconds\":%.3f,\"samples_per_s\":%.2f,\"final\":%s}\n",
                  s.epochs_done, static_cast<long long>(s.steps), s.seconds, s.samples_per_s,
                  s.records.empty() ? "null" : to_json(s.records.back()).c_str());
    }
    return 0;
  });
}
