#pragma once
// Shared by the authenticated-process tests (test_auth_drivers, test_auth_collect_eval,
// test_estop_tool): a key made by gap-keygen in a private directory, children started with
// the policy and their sender id in the environment (as gap-launch's [auth] hands them over),
// tools run to their end while the test keeps handling LCM, and AUTH_STATUS per sender.
#include <sys/stat.h>
#include <unistd.h>

#include <gap/auth_status_t.hpp>

#include <catch2/catch.hpp>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "hardware_rig.hpp"
#include "run_process.hpp"

extern char** environ;

namespace gap::testing {

/// A private directory (removed at the end) with the robot's key, made by gap-keygen.
struct AuthKeyDir {
  std::filesystem::path dir;
  std::string key;
  explicit AuthKeyDir(const std::string& name) {
    std::string tmpl = "/tmp/gap-test-" + name + "-XXXXXX";
    REQUIRE(::mkdtemp(tmpl.data()) != nullptr);
    dir = tmpl;
    key = (dir / "robot.key").string();
    const auto made = run_process(kBin + "gap-keygen " + key);
    INFO(made.output);
    REQUIRE(made.code == 0);
    struct stat st {};
    REQUIRE(::stat(key.c_str(), &st) == 0);
    REQUIRE((st.st_mode & 0777) == 0600);
  }
  ~AuthKeyDir() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  AuthKeyDir(const AuthKeyDir&) = delete;
  AuthKeyDir& operator=(const AuthKeyDir&) = delete;
  std::string file(const std::string& name) const { return (dir / name).string(); }
};

/// This process's environment without GAP_AUTH, GAP_AUTH_SENDER and LCM_DEFAULT_URL (the
/// test's own choices), plus `extra` ("K=V" each).
inline std::vector<std::string> child_env(const std::vector<std::string>& extra = {}) {
  std::vector<std::string> env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string kv = *e;
    const std::string k = kv.substr(0, kv.find('='));
    if (k != "GAP_AUTH" && k != "GAP_AUTH_SENDER" && k != "LCM_DEFAULT_URL") env.push_back(kv);
  }
  env.insert(env.end(), extra.begin(), extra.end());
  return env;
}

/// The environment of a child that runs with `policy` ($GAP_AUTH) as `sender`.
inline std::vector<std::string> auth_env(const std::string& policy, const std::string& sender) {
  return child_env({"GAP_AUTH=" + policy, "GAP_AUTH_SENDER=" + sender});
}

/// hw_spawn with an environment of its own.
inline std::unique_ptr<gap::ChildProcess> spawn_env(std::vector<std::string> argv, const std::string& log,
                                                    std::vector<std::string> env) {
  gap::ChildSpec spec;
  spec.argv = std::move(argv);
  spec.env = std::move(env);
  spec.output = log;
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  return std::make_unique<gap::ChildProcess>(spec);
}

struct ToolRun {
  int code = -1;       ///< exit code; 137 if it had to be killed after the timeout
  std::string output;  ///< stdout and stderr
};

/// Runs a tool to its end, calling `pump` (the test's LCM handling) meanwhile.
inline ToolRun run_pumping(std::vector<std::string> argv, const std::string& log, std::vector<std::string> env,
                           const std::function<void()>& pump, double timeout_s = 60.0) {
  auto child = spawn_env(std::move(argv), log, std::move(env));
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(timeout_s * 1e6);
  ToolRun r;
  while ((r.code = child->poll()) < 0 && gap::monotonic_us() < deadline) pump();
  if (r.code < 0) r.code = child->stop(SIGKILL, 5.0);
  r.output = hw_read(log);
  return r;
}

/// The newest AUTH_STATUS of each sender.
struct AuthStatusBook {
  explicit AuthStatusBook(gap::LcmNode& node) : sub(node, gap::channels::kAuthStatus, 1000) {}
  void drain() {
    gap::auth_status_t s{};
    while (sub.pop_into(&s)) latest[s.sender] = s;
  }
  /// The newest from `sender` (zeros before the first).
  gap::auth_status_t of(const std::string& sender) {
    drain();
    const auto it = latest.find(sender);
    return it == latest.end() ? gap::auth_status_t{} : it->second;
  }
  bool heard(const std::string& sender) {
    drain();
    return latest.count(sender) != 0;
  }
  gap::QueuedSubscription<gap::auth_status_t> sub;
  std::map<std::string, gap::auth_status_t> latest;
};

/// One line of an AUTH_STATUS, for the test's output.
inline std::string auth_line(const gap::auth_status_t& a) {
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "%s: signed %lld verified %lld fail-safe %lld rejected %lld (unsigned %lld bad MAC %lld replay %lld "
                "stale %lld sender %lld)",
                a.sender.c_str(), static_cast<long long>(a.messages_signed), static_cast<long long>(a.messages_verified),
                static_cast<long long>(a.fail_safe_accepted), static_cast<long long>(a.rejected),
                static_cast<long long>(a.rejected_unsigned), static_cast<long long>(a.rejected_bad_mac),
                static_cast<long long>(a.rejected_replay), static_cast<long long>(a.rejected_stale),
                static_cast<long long>(a.rejected_sender));
  return buf;
}

}  // namespace gap::testing
