// gap-bench dataset: dataset building throughput in MB/s of log, on a synthetic log shaped
// like gap-collect's (ARM_STATE at 1 kHz, two rgb8 cameras at 30 Hz, 10 Hz chunks).
// Optional argument: number of episodes (default 20).
#include <CLI/CLI.hpp>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <iostream>

#include "gap/common/app.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/synthetic_log.hpp"

namespace fs = std::filesystem;
using namespace gap::trainer;

namespace {

int run_bench(int episodes) {
  const fs::path dir = fs::temp_directory_path() / ("gap-bench-dataset-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  SyntheticLogSpec spec;
  spec.episodes = episodes;
  spec.min_ticks = 150;
  spec.max_ticks = 200;
  spec.state_rate_hz = 1000;
  spec.camera_rate_hz = 30;
  spec.image_width = 128;
  spec.image_height = 128;
  const std::string log = (dir / "bench.lcmlog").string();
  write_synthetic_log(log, spec);
  BuildOptions o;  // 96 x 96, both cameras
  // Warm the page cache the way a second pass over recorded logs would find it.
  build_dataset({log}, (dir / "warm").string(), o);
  const std::clock_t c0 = std::clock();
  const auto t0 = std::chrono::steady_clock::now();
  const BuildReport r = build_dataset({log}, (dir / "ds").string(), o);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  const double mb = static_cast<double>(r.bytes) / 1e6;
  nlohmann::json j = {{"bench", "dataset"},
                      {"log_mb", mb},
                      {"events", r.events},
                      {"episodes", r.episodes_kept},
                      {"samples", r.samples},
                      {"seconds", s},
                      {"cpu_seconds", cpu},
                      {"mb_per_s", mb / s},
                      {"mb_per_cpu_s", mb / cpu},
                      {"limit_mb_per_s", 50.0},
                      {"ok", mb / s >= 50.0},
                      {"shape", "ARM_STATE 1 kHz, 2 x rgb8 128x128 at 30 Hz, 10 Hz chunks; stored at 96x96"}};
  fs::remove_all(dir);
  std::cout << j.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench dataset: gap-train dataset build speed on a synthetic lcm-logger log (JSON on stdout)", "gap-bench dataset"};
  int episodes = 20;
  app.add_option("episodes", episodes, "episodes in the synthetic log")->capture_default_str()->check(CLI::Range(1, 100000));
  return gap::run_main(app, argc, argv, [&] { return run_bench(episodes); });
}
