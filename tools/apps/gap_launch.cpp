// gap-launch: start and supervise a stack described by a launch file (see launch_spec.hpp).
#include <filesystem>

#include "gap/common/app.hpp"
#include "gap/tools/launch_spec.hpp"
#include "gap/tools/supervisor.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-launch: start the processes of a launch file in dependency order, prefix and log\n"
               "their output, restart them per policy, and stop them in reverse order on SIGINT/SIGTERM.\n"
               "No child outlives gap-launch, even if it is killed with SIGKILL. [health] lines report\n"
               "process faults and recoveries, episode outcomes and a periodic summary (docs/LAUNCH.md).",
               "gap-launch"};
  std::string file;
  bool check = false;
  std::vector<std::string> words;
  app.add_option("file", file, "Launch file (TOML), e.g. launch/sim.toml")->required();
  app.add_option("args", words, "Launch arguments name=value for the file's [args] (docs/LAUNCH.md)");
  app.add_flag("--check", check, "Validate the launch file and print the start order; start nothing");
  gap::tools::SupervisorOptions options;
  bool no_health = false;
  app.add_option("--health-interval", options.health_interval_s,
                 "Seconds between one-line [health] summaries (0: none; state changes are still printed)")
      ->check(CLI::Range(0.0, 86400.0))->capture_default_str();
  app.add_flag("--no-health", no_health, "Do not watch the bus: no [health] lines at all");
  return gap::run_main(app, argc, argv, [&]() -> int {
    gap::tools::LaunchSpec spec;
    try {
      spec = gap::tools::load_launch_file(file, gap::tools::parse_launch_args(words));
    } catch (const gap::tools::LaunchError& e) {
      std::fprintf(stderr, "gap-launch: %s\n", e.what());
      return gap::kExitConfigError;
    }
    const std::string bin_dir = std::filesystem::canonical("/proc/self/exe").parent_path().string();
    if (check) {
      int missing = 0;
      if (!spec.arguments.empty()) {  // the values this run would use, defaults included
        std::string text;
        for (const auto& [name, value] : spec.arguments) text += " " + name + "=" + value;
        std::printf("%s: arguments%s\n", file.c_str(), text.c_str());
      }
      std::printf("%s: launch '%s', %zu processes, start order:\n", file.c_str(), spec.name.c_str(),
                  spec.processes.size());
      for (const auto& p : spec.processes) {
        const std::string resolved = gap::tools::resolve_command(p.command, bin_dir);
        std::printf("  %-12s %s%s (restart %s%s%s)\n", p.name.c_str(),
                    resolved.empty() ? p.command.c_str() : resolved.c_str(), resolved.empty() ? " [NOT FOUND]" : "",
                    gap::tools::restart_policy_name(p.restart),
                    p.ready_channel.empty() ? "" : ", ready on ", p.ready_channel.c_str());
        if (!p.args.empty()) {  // the words as the process gets them, after arguments and conditionals
          std::string line;
          for (const auto& a : p.args)
            line += " " + (a.empty() || a.find_first_of(" \t'\"") != std::string::npos ? "'" + a + "'" : a);
          std::printf("  %-12s%s\n", "", line.c_str());
        }
        if (resolved.empty()) ++missing;
      }
      if (missing > 0) {
        std::fprintf(stderr, "gap-launch: %d command(s) not found (build first: ./run build)\n", missing);
        return gap::kExitConfigError;
      }
      return 0;
    }
    options.bin_dir = bin_dir;
    options.health = !no_health;
    try {
      gap::tools::Supervisor supervisor(std::move(spec), options);
      return supervisor.run();
    } catch (const gap::tools::LaunchError& e) {
      std::fprintf(stderr, "gap-launch: %s\n", e.what());
      return gap::kExitConfigError;
    }
  });
}
