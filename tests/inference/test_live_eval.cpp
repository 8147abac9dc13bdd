// gap-eval --live: the real processes (gap-sim, gap-servo, gap-infer under gap-launch) on a
// private udpm URL, one short episode with a small synthetic checkpoint: results.json and
// results.md are written, and no process of the stack is left afterwards. Real time: only
// what does not depend on timing is checked, with generous limits.
#include <catch2/catch.hpp>

#include <dirent.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "gap/inference/live_eval.hpp"
#include "gap/inference/synthetic_checkpoint.hpp"

using namespace gap::inference;
namespace fs = std::filesystem;

namespace {

fs::path test_dir() { return fs::path(GAP_BINARY_DIR) / "test-data" / ("live-" + std::to_string(getpid())); }

struct Cleanup {
  ~Cleanup() {
    std::error_code ec;
    fs::remove_all(test_dir(), ec);
  }
} cleanup;

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Processes (other than this one) whose command line or environment mentions `needle`.
std::vector<std::string> processes_mentioning(const std::string& needle) {
  std::vector<std::string> out;
  DIR* d = opendir("/proc");
  if (d == nullptr) return out;
  while (dirent* e = readdir(d)) {
    const std::string name = e->d_name;
    if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    if (std::stol(name) == getpid()) continue;
    for (const char* what : {"cmdline", "environ"}) {
      std::string s = slurp(fs::path("/proc") / name / what);
      if (s.find(needle) != std::string::npos) {
        for (char& c : s)
          if (c == '\0') c = ' ';
        out.push_back(name + ": " + s.substr(0, 200));
        break;
      }
    }
  }
  closedir(d);
  return out;
}

struct Exit {
  int code = -1;
  std::string err;
};

Exit gap_eval(const std::string& args) {
  const fs::path err = test_dir() / "stderr.txt";
  const std::string cmd = std::string(GAP_BINARY_DIR) + "/bin/gap-eval " + args + " > " +
                          (test_dir() / "stdout.txt").string() + " 2> " + err.string();
  const int st = std::system(cmd.c_str());
  Exit e;
  e.code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  e.err = slurp(err);
  return e;
}

std::string config_dir() { return std::string(GAP_SOURCE_DIR) + "/config"; }

}  // namespace

TEST_CASE("gap-eval --live runs one episode with the real processes and leaves none behind", "[live][process]") {
  fs::create_directories(test_dir());
  SyntheticCheckpointOptions o;
  o.image_size = 32;
  const std::string ckpt = make_synthetic_checkpoint((test_dir() / "ckpt").string(), o);
  const std::string url = "udpm://239.255.76.67:" + std::to_string(free_udp_port()) + "?ttl=0";
  const fs::path out = test_dir() / "out";
  const Exit e = gap_eval("--live --policy " + ckpt + " --episodes 1 --time-limit 4 --seed-base 7 --out " +
                          out.string() + " --config-dir " + config_dir() + " --lcm-url '" + url +
                          "' --ready-timeout 300 --set infer.threads=1");
  const std::string launch_log = slurp(out / "live" / "cpu-small.launch.log");
  INFO("stderr:\n" << e.err << "\ngap-launch output:\n" << launch_log);
  REQUIRE(e.code == 0);
  const auto j = nlohmann::json::parse(slurp(out / "results.json"));
  REQUIRE(j["rollouts"].size() == 1);
  const auto& r = j["rollouts"][0];
  CHECK(r["policy"] == "cpu-small");
  CHECK(r["task"] == "pick_place");
  CHECK(r["placement"] == "id");
  CHECK(r["placement_seed"] == 7);
  // The episode ends at success or at the 4 s limit, detected on a 10 Hz SIM_TASK.
  const double duration = r["duration_s"].get<double>();
  CHECK(duration > 0.0);
  CHECK(duration < 4.5);
  if (!r["success"].get<bool>()) CHECK(duration >= 4.0);
  CHECK(r["steps"].get<int64_t>() > 0);  // gap-infer's chunks were heard during the episode
  CHECK(slurp(out / "results.md").find("| cpu-small |") != std::string::npos);
  // The generated launch file is what ran, on our URL; gap-launch stopped its stack cleanly.
  CHECK(slurp(out / "live" / "cpu-small.launch.toml").find(url) != std::string::npos);
  CHECK(launch_log.find("stopped (exit code 0)") != std::string::npos);
  // No process of the stack is left: none mentions the URL (gap-launch exports it as
  // LCM_DEFAULT_URL to every child) or the output directory.
  const std::string port = url.substr(url.rfind(':') + 1, url.find('?') - url.rfind(':') - 1);
  const auto left = processes_mentioning("239.255.76.67:" + port);
  INFO("left: " << (left.empty() ? "" : left.front()));
  CHECK(left.empty());
  CHECK(processes_mentioning(out.string()).empty());
}

TEST_CASE("gap-eval --live: a checkpoint gap-infer cannot load stops the stack with a clear error", "[live][process]") {
  fs::create_directories(test_dir());
  const fs::path bad = test_dir() / "garbage.ckpt";
  std::ofstream(bad) << "not a checkpoint\n";
  const std::string url = "udpm://239.255.76.67:" + std::to_string(free_udp_port()) + "?ttl=0";
  const fs::path out = test_dir() / "bad";
  const Exit e = gap_eval("--live --policy " + bad.string() + " --episodes 1 --time-limit 2 --out " + out.string() +
                          " --config-dir " + config_dir() + " --lcm-url '" + url + "' --ready-timeout 300");
  INFO(e.err);
  CHECK(e.code == 1);
  CHECK(e.err.find("the live stack stopped") != std::string::npos);
  CHECK(e.err.find("cannot load policy") != std::string::npos);  // gap-infer's own reason, from its output
  const std::string port = url.substr(url.rfind(':') + 1, url.find('?') - url.rfind(':') - 1);
  CHECK(processes_mentioning("239.255.76.67:" + port).empty());
  // A missing checkpoint is refused before anything starts.
  const Exit m = gap_eval("--live --policy " + (test_dir() / "nope.ckpt").string() + " --out " + out.string());
  CHECK(m.code == 2);  // a usage error (docs/DEVELOPING.md, "Command-line contract")
  CHECK(m.err.find("no checkpoint file") != std::string::npos);
}
