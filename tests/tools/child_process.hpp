#pragma once
// Test helper: run a command as a child in its own process group, collect its output in a
// background thread, wait for lines with generous deadlines, signal it, reap it.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace gap::tools::testing {

class ChildProcess {
 public:
  explicit ChildProcess(const std::vector<std::string>& argv, const std::vector<std::string>& extra_env = {}) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe");
    std::vector<std::string> store = argv;
    std::vector<char*> args;
    for (auto& s : store) args.push_back(s.data());
    args.push_back(nullptr);
    std::vector<std::string> env_store = extra_env;
    pid_ = fork();
    if (pid_ == 0) {
      setpgid(0, 0);
      dup2(fds[1], 1);
      dup2(fds[1], 2);
      close(fds[0]);
      close(fds[1]);
      for (auto& e : env_store) putenv(e.data());
      execvp(args[0], args.data());
      _exit(127);
    }
    setpgid(pid_, pid_);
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
    if (!reaped_) {
      kill(-pid_, SIGKILL);
      wait_exit(10.0);
    }
    if (reader_.joinable()) reader_.join();
    close(fd_);
  }
  pid_t pid() const { return pid_; }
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
  void signal(int sig) { kill(pid_, sig); }
  /// Wait for exit; returns the waitpid status, or -1 on timeout.
  int wait_exit(double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < deadline) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        reaped_ = true;
        status_ = status;
        if (reader_.joinable()) reader_.join();
        return status;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }
  bool running() {
    int status = 0;
    if (reaped_) return false;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      reaped_ = true;
      status_ = status;
      return false;
    }
    return true;
  }

 private:
  pid_t pid_ = -1;
  int fd_ = -1;
  bool reaped_ = false;
  int status_ = 0;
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
