#pragma once
// Test helper: run a command as a child in its own process group (gap::ChildProcess), collect
// its output (stdout and stderr) in a background thread, wait for lines with generous
// deadlines, signal it, reap it.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "gap/common/child_process.hpp"

extern char** environ;

namespace gap::tools::testing {

class ChildProcess {
 public:
  /// `extra_env` ("K=V") is added to this process's environment (replacing the same keys).
  explicit ChildProcess(const std::vector<std::string>& argv, const std::vector<std::string>& extra_env = {}) {
    int fds[2];
    // Close-on-exec: only the child's stdout / stderr (dup2'd) keep the write end open.
    if (pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error("pipe");
    gap::ChildSpec spec;
    spec.argv = argv;
    spec.env = extra_env.empty() ? std::vector<std::string>{} : environment_with(extra_env);
    spec.own_group = true;
    spec.output_fd = fds[1];
    try {
      child_ = std::make_unique<gap::ChildProcess>(spec);
    } catch (...) {
      close(fds[0]);
      close(fds[1]);
      throw;
    }
    close(fds[1]);
    fd_ = fds[0];
    reader_ = std::thread([this] {
      char buf[4096];
      for (;;) {
        const ssize_t n = read(fd_, buf, sizeof buf);
        if (n <= 0) break;
        std::lock_guard<std::mutex> lock(mutex_);
        output_.append(buf, static_cast<size_t>(n));
        cv_.notify_all();
      }
    });
  }
  ~ChildProcess() {
    if (child_->poll() < 0) {
      child_->signal(SIGKILL);  // its whole group
      wait_exit(10.0);
    }
    if (reader_.joinable()) reader_.join();
    close(fd_);
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const { return child_->pid(); }
  std::string output() {
    std::lock_guard<std::mutex> lock(mutex_);
    return output_;
  }
  /// Wait until the output contains `text` (at least `count` times).
  bool wait_for(const std::string& text, double timeout_s, int count = 1) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return occurrences(text) >= count; });
  }
  int occurrences(const std::string& text) const {
    int n = 0;
    for (size_t pos = output_.find(text); pos != std::string::npos; pos = output_.find(text, pos + 1)) ++n;
    return n;
  }
  /// `sig` to the child itself (not its group: what it does with its own children is what
  /// the tests look at).
  void signal(int sig) {
    if (child_->poll() < 0) kill(child_->pid(), sig);
  }
  /// Wait for exit; returns the waitpid status, or -1 on timeout.
  int wait_exit(double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < deadline) {
      if (child_->poll() >= 0) {
        if (reader_.joinable()) reader_.join();
        return child_->wait_status();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }
  bool running() { return child_->poll() < 0; }

 private:
  static std::vector<std::string> environment_with(const std::vector<std::string>& extra) {
    std::vector<std::string> env;
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string kv = *e;
      const std::string key = kv.substr(0, kv.find('=') + 1);
      bool replaced = false;
      for (const auto& x : extra) replaced = replaced || x.compare(0, key.size(), key) == 0;
      if (!replaced) env.push_back(kv);
    }
    env.insert(env.end(), extra.begin(), extra.end());
    return env;
  }

  std::unique_ptr<gap::ChildProcess> child_;
  int fd_ = -1;
  std::thread reader_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::string output_;
};

/// True once no process with this pid exists (zombies of ours are reaped on the way).
inline bool process_gone(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, WNOHANG);  // reap if it was reparented to us (subreaper)
  return kill(pid, 0) != 0 && errno == ESRCH;
}

inline bool wait_gone(pid_t pid, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    if (process_gone(pid)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return process_gone(pid);
}

/// A udpm URL with a port of this test process's own.
inline std::string unique_udpm_url(int salt = 0) {
  return "udpm://239.255.76.67:" + std::to_string(10000 + (getpid() * 7 + salt) % 40000) + "?ttl=0";
}

}  // namespace gap::tools::testing
