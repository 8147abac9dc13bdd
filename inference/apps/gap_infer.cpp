// gap-infer: the 10 Hz policy process (docs/inference.md).
#include <filesystem>
#include <system_error>

#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/inference/checkpoint_backend.hpp"
#include "gap/inference/infer_node.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-infer: run a trained policy at 10 Hz. Subscribes ARM_STATE and the cameras the\n"
               "policy was trained on, publishes POLICY_ACTION chunks stamped with the observation's\n"
               "utime (absolute end-effector targets for gap-servo), PHASE (online rho) and INFER_STATUS.\n"
               "A tick with missing or stale inputs publishes nothing; an overrun skips ticks.",
               "gap-infer"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  gap::inference::InferConfig config;
  std::string checkpoint;
  app.add_option("--checkpoint", checkpoint, "Checkpoint from gap-train policy (same as --set infer.checkpoint=...)");
  return gap::run_main(app, argc, argv, [&]() -> int {
    gap::ConfigSchema schema;
    config.bind(schema);
    if (!gap::apply_standard_options(options, schema)) return 0;
    // A path from the command line is relative to the working directory (a launch file's
    // "--checkpoint out/x.ckpt" from the repository root); one from the file to the file.
    if (!checkpoint.empty())
      config.checkpoint = checkpoint;
    else if (!config.checkpoint.empty())
      config.checkpoint = gap::resolve_path(schema.base_dir(), config.checkpoint);
    if (config.checkpoint.empty()) throw gap::ConfigError("--checkpoint", "infer.checkpoint", "no checkpoint given");
    // Checked here: libtorch's own error for a missing file is a page of stack trace.
    if (std::error_code ec; !std::filesystem::is_regular_file(config.checkpoint, ec))
      throw gap::ConfigError(checkpoint.empty() ? "infer.checkpoint" : "--checkpoint", "infer.checkpoint",
                             "no such file: " + config.checkpoint);
    gap::install_stop_signal_handlers();
    auto backends = gap::inference::load_checkpoint(config.checkpoint, config.device, config.threads);
    GAP_LOG_INFO("loaded %s: H = %d, L = %d, %zu camera(s), phase model %s, device %s, frame cache %s",
                 config.checkpoint.c_str(), backends.policy->history(), backends.policy->horizon(),
                 backends.policy->cameras().size(), backends.phase ? "yes" : "no", config.device.c_str(),
                 config.frame_cache ? "on" : "off");
    gap::LcmNode node(options.lcm_url);
    gap::inference::InferNode infer(node, std::move(backends.policy), std::move(backends.phase), config);
    GAP_LOG_INFO("running on %s", node.url().c_str());
    while (!gap::stop_requested()) {
      node.handle_for(5);
      infer.poll(gap::monotonic_us());
    }
    const auto& s = infer.status();
    GAP_LOG_INFO("stopped: %lld ticks, %lld chunks, skipped %lld missing / %lld stale / %lld overrun",
                 static_cast<long long>(s.ticks), static_cast<long long>(s.published),
                 static_cast<long long>(s.skipped_missing), static_cast<long long>(s.skipped_stale),
                 static_cast<long long>(s.skipped_overrun));
    return 0;
  });
}
