// spawn_child and ChildProcess (child_process.hpp).
#include "gap/common/child_process.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>
#include <thread>

namespace gap {
namespace {

std::vector<char*> pointers(std::vector<std::string>& v) {
  std::vector<char*> out;
  for (auto& s : v) out.push_back(s.data());
  out.push_back(nullptr);
  return out;
}

// In the child, between fork and exec: async-signal-safe calls only.
[[noreturn]] void exec_child(const ChildSpec& spec, pid_t parent, char* const* argv, char* const* envp,
                             const char* fail_msg, size_t fail_len) {
  if (spec.own_group) setpgid(0, 0);
  if (spec.death_signal != 0) {
    prctl(PR_SET_PDEATHSIG, spec.death_signal);
    if (getppid() != parent) _exit(127);  // the parent died before prctl
  }
  if (spec.stdin_null) {
    const int in = open("/dev/null", O_RDONLY);
    if (in >= 0) dup2(in, STDIN_FILENO);
  }
  const int out = spec.output_fd >= 0 ? spec.output_fd
                  : spec.output.empty() ? -1
                                        : open(spec.output.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (out >= 0) {
    dup2(out, STDOUT_FILENO);
    dup2(out, STDERR_FILENO);
  }
  // Handlers do not survive exec, but ignored signals and the mask do: reset both.
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  for (int sig : {SIGINT, SIGTERM, SIGHUP, SIGCHLD, SIGPIPE, SIGQUIT}) sigaction(sig, &dfl, nullptr);
  sigset_t none;
  sigemptyset(&none);
  sigprocmask(SIG_SETMASK, &none, nullptr);
  if (envp != nullptr)
    execvpe(argv[0], argv, envp);
  else
    execvp(argv[0], argv);
  ssize_t ignored = write(STDERR_FILENO, fail_msg, fail_len);
  (void)ignored;
  _exit(127);
}

}  // namespace

pid_t spawn_child(const ChildSpec& spec) {
  if (spec.argv.empty()) throw std::runtime_error("spawn_child: no command");
  // Everything the child needs is built before fork: no allocation after it.
  std::vector<std::string> args = spec.argv, env = spec.env;
  const std::vector<char*> argv = pointers(args);
  const std::vector<char*> envp = pointers(env);
  const std::string fail = spec.argv[0] + ": cannot execute\n";
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) exec_child(spec, parent, argv.data(), spec.env.empty() ? nullptr : envp.data(), fail.data(), fail.size());
  if (spec.own_group) setpgid(pid, pid);  // also here: the group exists before we might signal it
  return pid;
}

int exit_code(int st) noexcept {
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
}

ChildProcess::ChildProcess(const ChildSpec& spec) : pid_(spawn_child(spec)), group_(spec.own_group) {}

ChildProcess::~ChildProcess() {
  if (!ended_) stop(SIGINT, 5.0);
}

int ChildProcess::poll() {
  if (ended_) return exit_code(status_);
  int st = 0;
  if (waitpid(pid_, &st, WNOHANG) != pid_) return -1;
  ended_ = true;
  status_ = st;
  return exit_code(st);
}

int ChildProcess::wait() {
  while (!ended_) {
    int st = 0;
    const pid_t r = waitpid(pid_, &st, 0);
    if (r == pid_) {
      ended_ = true;
      status_ = st;
    } else if (r < 0 && errno != EINTR) {
      ended_ = true;  // not our child any more (reaped elsewhere): nothing to wait for
    }
  }
  return exit_code(status_);
}

void ChildProcess::signal(int sig) {
  if (poll() < 0) kill(group_ ? -pid_ : pid_, sig);
}

int ChildProcess::stop(int sig, double grace_s) {
  if (poll() >= 0) return exit_code(status_);
  signal(sig);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(grace_s);
  while (poll() < 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (!ended_) {
    if (group_) kill(-pid_, SIGKILL);
    kill(pid_, SIGKILL);
  }
  return wait();
}

}  // namespace gap
