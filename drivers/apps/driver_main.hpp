#pragma once
// The one main of gap-driver-can and gap-driver-serial: command line, config + robot, the
// driver, run on LCM. The two executables differ only in a DriverMain (their names, the
// config struct with its schema binding, the factory).
#include <cstdio>
#include <memory>
#include <string>

#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/common/realtime.hpp"
#include "gap/drivers/driver_config.hpp"
#include "gap/drivers/driver_node.hpp"

namespace gap::drivers {

/// What tells one driver executable from the other.
template <class Config>
struct DriverMain {
  const char* name;         ///< executable name, e.g. "gap-driver-can"
  const char* description;  ///< --help text
  void (*bind)(ConfigSchema& schema, Config* config);
  std::unique_ptr<ArmDriver> (*make)(const Config& config, const RobotModel& model, const std::string& source);
};

inline int run_driver(ArmDriver& driver, const StandardOptions& options, const SafetyConfig& safety,
                      const RealtimeConfig& realtime) {
  LcmNode lcm(options.lcm_url);
  rt_log_start();
  if (realtime.enable) {
    RealtimeOptions ro;
    ro.enable = true;
    ro.priority = realtime.priority;
    ro.cpu = realtime.cpu;
    const RealtimeResult r = apply_realtime(ro);
    if (!r.all_ok(ro)) GAP_LOG_WARN("real-time set-up incomplete: %s", r.message.c_str());
  }
  install_stop_signal_handlers();
  DriverNode node(lcm, driver, safety.status_hz);
  GAP_LOG_INFO("%s driver on %s, %d actuators, %.0f Hz, LCM %s", driver.backend().kind(),
               driver.backend().bus_name().c_str(), driver.backend().num_actuators(), safety.rate_hz,
               lcm.url().c_str());
  const int rc = node.run(safety.rate_hz);
  GAP_LOG_INFO("stopped after %lld cycles (%lld overruns)", static_cast<long long>(driver.cycles()),
               static_cast<long long>(node.overruns()));
  return rc;
}

template <class Config>
int driver_main(int argc, char** argv, const DriverMain<Config>& d) {
  CLI::App app{d.description, d.name};
  StandardOptions options;
  add_standard_options(app, options);
  bool realtime = false;
  app.add_flag("--realtime", realtime, "SCHED_FIFO + mlockall for the bus cycle (same as --set realtime.enable=true)");
  Config config;
  ConfigSchema schema;
  d.bind(schema, &config);
  app.footer("Configuration keys (--config FILE, --set key=value):\n" + schema.describe());
  return run_main(app, argc, argv, [&]() {
    if (realtime) options.overrides.push_back("realtime.enable=true");
    // Bus ids, models and directions belong to one arm: defaults would be a guess, so say what
    // is missing instead of the first key the defaults leave empty (--print-config shows them).
    if (options.config_file.empty() && !options.print_config)
      throw ConfigError("command line", "", "--config is required: a driver has no safe default (e.g. config/" +
                                                  std::string(d.name).substr(4) + ".toml)");
    if (!apply_standard_options(options, schema)) return 0;
    const std::string source = options.config_file.empty() ? "defaults" : options.config_file;
    const RobotModel model = load_robot(config.robot, schema.base_dir());
    auto driver = d.make(config, model, source);
    return run_driver(*driver, options, config.safety, config.realtime);
  });
}

}  // namespace gap::drivers
