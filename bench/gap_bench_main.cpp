// gap-bench: runs the benchmark binaries gap-bench-<name> that sit beside it, and adds to the
// JSON object each prints an "environment" section measured the same way for all of them:
// wall and CPU time of the whole run (the benchmark and its children, e.g. the Python
// reference), the load average before, during (max) and after, the core count, the BLAS
// library, and `load_too_high` with a warning when the machine was oversubscribed: the load
// average counts this run's own threads too, so the test is max(load at start + this run's
// busy cores, max load during the run) > cores + 0.5 (the half core absorbs the 1-minute
// average's noise). Then absolute times and ratios are not comparable with a quiet run.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "gap/common/clock.hpp"

namespace fs = std::filesystem;

namespace {

std::string loadavg_text() {
  const auto a = gap::load_average();
  char b[64];
  std::snprintf(b, sizeof b, "%.2f %.2f %.2f", a[0], a[1], a[2]);
  return b;
}

std::string blas_library() {
  std::error_code ec;
  const fs::path p = fs::canonical("/usr/lib/x86_64-linux-gnu/libblas.so.3", ec);
  return ec ? "unknown" : p.string();
}

}  // namespace

int main(int argc, char** argv) {
  const fs::path self = fs::canonical("/proc/self/exe");
  const fs::path dir = self.parent_path();
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("gap-bench-", 0) == 0) names.push_back(n.substr(10));
  }
  std::sort(names.begin(), names.end());
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::printf("gap-bench: gap-stack benchmarks; each prints one JSON object on stdout, to which gap-bench\n"
                "adds \"environment\": wall and CPU time, load average (start / max / end), cores, BLAS, and\n"
                "load_too_high when the load average exceeded the cores (results then not comparable).\n"
                "usage: gap-bench NAME [options]   (gap-bench NAME --help for its options)\n"
                "benchmarks:");
    for (const auto& n : names) std::printf(" %s", n.c_str());
    std::printf("\n");
    return argc < 2 ? 2 : 0;
  }
  const fs::path target = dir / ("gap-bench-" + std::string(argv[1]));
  if (!fs::exists(target)) {
    std::fprintf(stderr, "gap-bench: no benchmark '%s' (have:", argv[1]);
    for (const auto& n : names) std::fprintf(stderr, " %s", n.c_str());
    std::fprintf(stderr, ")\n");
    return 2;
  }
  std::vector<char*> args;
  std::string path = target.string();
  args.push_back(path.data());
  for (int i = 2; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);

  int out[2];
  if (pipe(out) != 0) {
    std::perror("gap-bench: pipe");
    return 1;
  }
  const std::string load_start = loadavg_text();
  const double load_start_1min = gap::load_average()[0];
  const double cpu0 = gap::children_cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid < 0) {
    std::perror("gap-bench: fork");
    return 1;
  }
  if (pid == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    close(out[1]);
    execv(path.c_str(), args.data());
    std::perror("gap-bench: exec");
    _exit(127);
  }
  close(out[1]);
  // The load while it runs: the 1-minute average, sampled every second.
  std::atomic<bool> done{false};
  std::atomic<double> load_max{gap::load_average()[0]};
  std::thread sampler([&] {
    while (!done.load()) {
      for (int i = 0; i < 10 && !done.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
      const double l = gap::load_average()[0];
      if (l > load_max.load()) load_max.store(l);
    }
  });
  std::string text;
  char buf[4096];
  for (ssize_t n; (n = read(out[0], buf, sizeof buf)) != 0;) {
    if (n < 0) {
      if (errno == EINTR) continue;
      break;
    }
    text.append(buf, static_cast<size_t>(n));
  }
  close(out[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  done.store(true);
  sampler.join();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = gap::children_cpu_seconds() - cpu0;
  const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);

  // Not one JSON object (--help, an error): pass it through untouched.
  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (rc != 0 || !j.is_object()) {
    std::fwrite(text.data(), 1, text.size(), stdout);
    return rc;
  }
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const double lmax = load_max.load();
  const double busy = wall > 0 ? cpu / wall : 0.0;
  const double demand = std::max(load_start_1min + busy, lmax);
  const bool too_high = demand > static_cast<double>(cores) + 0.5;
  nlohmann::json env{{"wall_s", wall},
                     {"cpu_s", cpu},
                     {"cores_busy", busy},
                     {"loadavg_start", load_start},
                     {"loadavg_max_1min", lmax},
                     {"loadavg_end", loadavg_text()},
                     {"cores", cores},
                     {"blas", blas_library()},
                     {"omp_wait_policy", std::getenv("OMP_WAIT_POLICY") != nullptr ? std::getenv("OMP_WAIT_POLICY") : ""},
                     {"cpu_demand", demand},
                     {"load_too_high", too_high}};
  if (too_high) {
    char w[512];
    std::snprintf(w, sizeof w,
                  "the machine was oversubscribed: load %.2f at start + %.2f cores busy here, max load %.2f, on %u "
                  "cores. Neighbours took CPU during the run: absolute times and side-by-side ratios are not comparable "
                  "with a quiet run (CPU times less so). Rerun when the load average is below the cores.",
                  load_start_1min, busy, lmax, cores);
    env["warning"] = w;
    std::fprintf(stderr, "gap-bench: WARNING: %s\n", w);
  }
  j["environment"] = env;
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}
