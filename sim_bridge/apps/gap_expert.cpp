// gap-expert: scripted demonstrator; SIM_TASK + ARM_STATE in, POLICY_ACTION + EXPERT_PHASE out.
#include "gap/common/app.hpp"
#include "gap/common/log.hpp"
#include "gap/sim_bridge/expert.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-expert: scripted demonstrator for the gap-sim tasks (publishes POLICY_ACTION through gap-servo)",
               "gap-expert"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  gap::sim_bridge::ExpertConfig config;
  gap::ConfigSchema schema;
  config.bind(schema);
  app.footer("Configuration keys (--set key=value):\n" + schema.describe());
  return gap::run_main(app, argc, argv, [&]() {
    if (!gap::apply_standard_options(options, schema)) return 0;
    gap::install_stop_signal_handlers();
    gap::LcmNode node(options.lcm_url);
    gap::sim_bridge::ExpertNode expert(node, config);
    GAP_LOG_INFO("waiting for SIM_TASK on %s", node.url().c_str());
    while (!gap::stop_requested()) node.handle_for(100);
    GAP_LOG_INFO("stopped after %lld chunks", static_cast<long long>(expert.chunks_total()));
    return 0;
  });
}
