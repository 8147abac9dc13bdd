#pragma once
/// @file child_process.hpp
/// Starting and stopping child processes (lcm-logger, gap-launch, a launch file's processes):
/// one fork + exec with the details every caller needs right (default signal dispositions and
/// an empty mask in the child, its own process group, death with the parent, output to a file
/// or descriptor, a clear message and exit 127 when exec fails).

#include <sys/types.h>

#include <string>
#include <vector>

namespace gap {

struct ChildSpec {
  std::vector<std::string> argv;  ///< argv[0]: a path, or a name looked up in PATH
  std::vector<std::string> env;   ///< the whole environment ("K=V"); empty: this process's
  bool own_group = false;         ///< setpgid(0, 0): a signal to -pid reaches its whole tree
  int death_signal = 0;           ///< PR_SET_PDEATHSIG: sent to it when the spawning thread dies; 0: none
  std::string output;             ///< stdout and stderr to this file (truncated); empty: inherited
  int output_fd = -1;             ///< stdout and stderr to this descriptor instead (e.g. a pipe's write end)
  bool stdin_null = false;        ///< stdin from /dev/null
};

/// fork + exec of `spec`. If exec fails the child writes "<argv[0]>: cannot execute" to its
/// stderr and exits 127. @return its pid. @throws std::runtime_error if argv is empty or fork fails.
pid_t spawn_child(const ChildSpec& spec);

/// A wait status as a shell reports it: the exit code, or 128 + the signal.
int exit_code(int wait_status) noexcept;

/// A child owned by one object: stopped (stop()) when it goes out of scope.
class ChildProcess {
 public:
  explicit ChildProcess(const ChildSpec& spec);
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const noexcept { return pid_; }
  /// Once it has ended (reaped here): its exit_code(); while it runs: -1.
  int poll();
  /// Blocks until it ends; its exit_code().
  int wait();
  /// Sends `sig` (to its group when own_group) without waiting; nothing once it has ended.
  void signal(int sig);
  /// Sends `sig` (to its group when own_group), waits up to `grace_s` for it to end, then
  /// SIGKILLs it (and its group) and waits. @return its exit_code().
  int stop(int sig, double grace_s);
  /// The raw wait status once ended (for WIFSIGNALED / WTERMSIG), else 0.
  int wait_status() const noexcept { return status_; }

 private:
  pid_t pid_ = -1;
  bool group_ = false, ended_ = false;
  int status_ = 0;
};

}  // namespace gap
