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

// The benchmarks beside this binary: gap-bench-NAME -> NAME, sorted.
std::vector<std::string> benchmark_names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("gap-bench-", 0) == 0) names.push_back(n.substr(10));
  }
  std::sort(names.begin(), names.end());
  return names;
}

void print_usage(const std::vector<std::string>& names) {
  std::printf("gap-bench: gap-stack benchmarks; each prints one JSON object on stdout, to which gap-bench\n"
              "adds \"environment\": wall and CPU time, load average (start / max / end), cores, BLAS, and\n"
              "load_too_high when the load average exceeded the cores (results then not comparable).\n"
              "usage: gap-bench NAME [options]   (gap-bench NAME --help for its options)\n"
              "benchmarks:");
  for (const auto& n : names) std::printf(" %s", n.c_str());
  std::printf("\n");
}

// One run of a benchmark: its stdout, exit code, wall and CPU time (its children included),
// and the load average at the start and its maximum while it ran.
struct Run {
  std::string text;
  int rc = 0;
  double wall_s = 0, cpu_s = 0;
  std::string load_start;
  double load_start_1min = 0, load_max = 0;
};

// Samples the 1-minute load average every second until stopped; the maximum seen.
class LoadSampler {
 public:
  LoadSampler() : max_(gap::load_average()[0]), thread_([this] { loop(); }) {}
  ~LoadSampler() { stop(); }
  LoadSampler(const LoadSampler&) = delete;
  LoadSampler& operator=(const LoadSampler&) = delete;
  double stop() {
    done_.store(true);
    if (thread_.joinable()) thread_.join();
    return max_.load();
  }

 private:
  void loop() {
    while (!done_.load()) {
      for (int i = 0; i < 10 && !done_.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
      const double l = gap::load_average()[0];
      if (l > max_.load()) max_.store(l);
    }
  }
  std::atomic<bool> done_{false};
  std::atomic<double> max_;
  std::thread thread_;
};

std::string read_all(int fd) {
  std::string text;
  char buf[4096];
  for (ssize_t n; (n = read(fd, buf, sizeof buf)) != 0;) {
    if (n < 0) {
      if (errno == EINTR) continue;
      break;
    }
    text.append(buf, static_cast<size_t>(n));
  }
  return text;
}

// fork + exec with the child's stdout (only: its stderr stays ours) into a pipe, which
// gap::spawn_child does not offer (it joins stdout and stderr). @return false on failure.
bool run_benchmark(const std::string& path, int argc, char** argv, Run* run) {
  std::vector<char*> args;
  std::string exe = path;
  args.push_back(exe.data());
  for (int i = 2; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);
  int out[2];
  if (pipe(out) != 0) {
    std::perror("gap-bench: pipe");
    return false;
  }
  run->load_start = loadavg_text();
  run->load_start_1min = gap::load_average()[0];
  const double cpu0 = gap::children_cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid < 0) {
    std::perror("gap-bench: fork");
    return false;
  }
  if (pid == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    close(out[1]);
    execv(exe.c_str(), args.data());
    std::perror("gap-bench: exec");
    _exit(127);
  }
  close(out[1]);
  LoadSampler sampler;
  run->text = read_all(out[0]);
  close(out[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  run->load_max = sampler.stop();
  run->wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  run->cpu_s = gap::children_cpu_seconds() - cpu0;
  run->rc = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return true;
}

// The "environment" section, with a warning on stderr when the machine was oversubscribed.
nlohmann::json environment(const Run& run) {
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const double busy = run.wall_s > 0 ? run.cpu_s / run.wall_s : 0.0;
  const double demand = std::max(run.load_start_1min + busy, run.load_max);
  const bool too_high = demand > static_cast<double>(cores) + 0.5;
  nlohmann::json env{{"wall_s", run.wall_s},
                     {"cpu_s", run.cpu_s},
                     {"cores_busy", busy},
                     {"loadavg_start", run.load_start},
                     {"loadavg_max_1min", run.load_max},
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
                  run.load_start_1min, busy, run.load_max, cores);
    env["warning"] = w;
    std::fprintf(stderr, "gap-bench: WARNING: %s\n", w);
  }
  return env;
}

}  // namespace

int main(int argc, char** argv) {
  const fs::path dir = fs::canonical("/proc/self/exe").parent_path();
  const std::vector<std::string> names = benchmark_names(dir);
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    print_usage(names);
    return argc < 2 ? 2 : 0;
  }
  const fs::path target = dir / ("gap-bench-" + std::string(argv[1]));
  if (!fs::exists(target)) {
    std::fprintf(stderr, "gap-bench: no benchmark '%s' (have:", argv[1]);
    for (const auto& n : names) std::fprintf(stderr, " %s", n.c_str());
    std::fprintf(stderr, ")\n");
    return 2;
  }
  Run run;
  if (!run_benchmark(target.string(), argc, argv, &run)) return 1;
  // Not one JSON object (--help, an error): pass it through untouched.
  nlohmann::json j = nlohmann::json::parse(run.text, nullptr, /*allow_exceptions=*/false);
  if (run.rc != 0 || !j.is_object()) {
    std::fwrite(run.text.data(), 1, run.text.size(), stdout);
    return run.rc;
  }
  j["environment"] = environment(run);
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}
