#include "gap/tools/supervisor.hpp"

#include <fcntl.h>
#include <lcm/lcm.h>
#include <poll.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <vector>

#include "gap/common/child_process.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/monitor/bus_monitor.hpp"

extern char** environ;

namespace gap::tools {

namespace {

int64_t now_us() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000 + ts.tv_nsec / 1000;
}

enum class ChildState { kPending, kRunning, kBackoff, kDone, kFailed };

struct Child {
  const ProcessSpec* spec = nullptr;
  std::string resolved;
  pid_t pid = -1;
  int out_fd = -1;
  std::string partial;
  FILE* log = nullptr;
  ChildState state = ChildState::kPending;
  bool ready = false;
  bool ever_started = false;
  int64_t started_us = 0;
  int64_t ready_deadline_us = 0;
  int64_t restart_at_us = 0;
  int consecutive_restarts = 0;
};

}  // namespace

struct Supervisor::Impl {
  LaunchSpec spec;
  SupervisorOptions options;
  std::vector<Child> children;
  sigset_t old_mask{};
  int signal_fd = -1;
  lcm_t* lcm = nullptr;
  std::vector<lcm_subscription_t*> subs;
  bool stopping = false;
  int exit_code = 0;
  // Shutdown state: index (into children, counting down) of the process being stopped.
  int stop_index = -1;
  int stop_step = 0;  // 0: not signalled yet, 1: SIGINT sent, 2: SIGTERM sent, 3: SIGKILL sent
  int64_t stop_deadline_us = 0;
  // Health lines (options.health): the bus as gap-top sees it, judged every kHealthPeriodUs.
  std::unique_ptr<monitor::BusMonitor> bus;
  monitor::HealthWatch watch;
  int64_t next_health_us = 0;
  int64_t next_summary_us = 0;
  static constexpr int64_t kHealthPeriodUs = 250000;
  // A flapping process (a servo on an overloaded PC) must not flood the output: at most
  // kHealthBudget change lines per kHealthBudgetUs, then one line saying how many were held back.
  static constexpr int kHealthBudget = 20;
  static constexpr int64_t kHealthBudgetUs = 10000000;
  int64_t budget_start_us = 0;
  int budget_used = 0;
  int budget_held = 0;

  void roll_budget(int64_t t) {
    if (t - budget_start_us < kHealthBudgetUs) return;
    if (budget_held > 0)
      say_as("health", "%d more state changes in the last %.0f s not shown (gap-top shows them live)", budget_held,
             static_cast<double>(kHealthBudgetUs) * 1e-6);
    budget_start_us = t;
    budget_used = budget_held = 0;
  }

  void health_change(const std::string& line, int64_t t) {
    roll_budget(t);
    if (budget_used < kHealthBudget) {
      ++budget_used;
      say_as("health", "%s", line.c_str());
    } else {
      ++budget_held;
    }
  }

  void say(const char* fmt, ...) __attribute__((format(printf, 2, 3))) {
    char text[1024];
    va_list args;
    va_start(args, fmt);
    std::vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    std::fprintf(options.out, "[launch] %s\n", text);
    std::fflush(options.out);
  }
  void say_as(const char* tag, const char* fmt, ...) __attribute__((format(printf, 3, 4))) {
    char text[2048];
    va_list args;
    va_start(args, fmt);
    std::vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    std::fprintf(options.out, "[%s] %s\n", tag, text);
    std::fflush(options.out);
  }

  static void on_ready_message(const lcm_recv_buf_t* /*rbuf*/, const char* channel, void* user) {
    auto* self = static_cast<Impl*>(user);
    for (auto& c : self->children) {
      if (!c.ready && c.state == ChildState::kRunning && c.spec->ready_channel == channel) {
        c.ready = true;
        self->say("%s ready (heard %s)", c.spec->name.c_str(), channel);
      }
    }
  }

  static void on_bus_message(const lcm_recv_buf_t* rbuf, const char* channel, void* user) {
    auto* self = static_cast<Impl*>(user);
    if (self->bus) self->bus->on_message(channel, rbuf->data, static_cast<int>(rbuf->data_size), now_us());
  }

  void health_tick() {
    if (!bus || stopping) return;  // while stopping, stale channels are expected, not news
    const int64_t t = now_us();
    if (t < next_health_us) return;
    next_health_us = t + kHealthPeriodUs;
    try {
      roll_budget(t);
      for (const auto& line : bus->take_events()) health_change(line, t);
      const monitor::Snapshot snap = bus->snapshot(t);
      for (const auto& line : watch.update(snap)) health_change(line, t);
      if (options.health_interval_s > 0 && t >= next_summary_us) {
        next_summary_us = t + static_cast<int64_t>(options.health_interval_s * 1e6);
        say_as("health", "%s", monitor::summary_line(snap).c_str());
      }
    } catch (const std::exception& e) {
      // The watch is a convenience: it never takes the stack down.
      say_as("health", "health watch stopped: %s", e.what());
      bus.reset();
    }
  }

  void setup() {
    sigset_t mask;
    sigemptyset(&mask);
    sigaddset(&mask, SIGCHLD);
    sigaddset(&mask, SIGINT);
    sigaddset(&mask, SIGTERM);
    sigaddset(&mask, SIGHUP);
    // Block before any thread (LCM's receive thread) exists, so only the signalfd sees them.
    sigprocmask(SIG_BLOCK, &mask, &old_mask);
    signal_fd = signalfd(-1, &mask, SFD_CLOEXEC | SFD_NONBLOCK);
    if (signal_fd < 0) throw LaunchError(std::string("signalfd: ") + std::strerror(errno));

    bool need_lcm = false;
    for (const auto& p : spec.processes) need_lcm = need_lcm || !p.ready_channel.empty();
    if (need_lcm || options.health) {
      // The children's URL: the launch file's, else what they resolve themselves.
      const std::string url = !spec.lcm_url.empty() ? spec.lcm_url : resolve_lcm_url("");
      lcm = lcm_create(url.c_str());
      if (lcm == nullptr && need_lcm) throw LaunchError("cannot open LCM at " + url);
    }
    if (lcm == nullptr && options.health) {
      // Only the watch wanted LCM: a stack that needs no bus still starts.
      say_as("health", "no health watch: cannot open LCM at %s", spec.lcm_url.empty() ? "the default URL" : spec.lcm_url.c_str());
    }
    if (lcm != nullptr) {
      for (const auto& p : spec.processes)
        if (!p.ready_channel.empty())
          subs.push_back(lcm_subscribe(lcm, p.ready_channel.c_str(), &Impl::on_ready_message, this));
      if (options.health) {
        bus = std::make_unique<monitor::BusMonitor>(monitor::MonitorOptions{}, now_us());
        lcm_subscription_t* all = lcm_subscribe(lcm, ".*", &Impl::on_bus_message, this);
        // A few seconds of a stack's ~2000 messages/s: LCM drops the newest when a queue is full.
        if (all != nullptr) lcm_subscription_set_queue_capacity(all, 5000);
        subs.push_back(all);
        next_summary_us = now_us() + static_cast<int64_t>(options.health_interval_s * 1e6);
      }
    }
    if (!spec.log_dir.empty()) std::filesystem::create_directories(spec.log_dir);

    for (const auto& p : spec.processes) {
      Child c;
      c.spec = &p;
      c.resolved = resolve_command(p.command, options.bin_dir);
      if (c.resolved.empty())
        throw LaunchError(spec.file + ": process '" + p.name + "': command '" + p.command +
                          "' not found in " + options.bin_dir + " or on PATH");
      if (!spec.log_dir.empty()) {
        const std::string path = spec.log_dir + "/" + p.name + ".log";
        c.log = std::fopen(path.c_str(), "a");
        if (c.log == nullptr) throw LaunchError("cannot open " + path + ": " + std::strerror(errno));
      }
      children.push_back(std::move(c));
    }
  }

  void teardown() {
    for (auto* s : subs) lcm_unsubscribe(lcm, s);
    if (lcm != nullptr) lcm_destroy(lcm);
    for (auto& c : children) {
      if (c.out_fd >= 0) close(c.out_fd);
      if (c.log != nullptr) std::fclose(c.log);
    }
    if (signal_fd >= 0) close(signal_fd);
    sigprocmask(SIG_SETMASK, &old_mask, nullptr);
  }

  bool spawn(Child& c) {
    ChildSpec cs;
    cs.argv.push_back(c.resolved);
    for (const auto& a : c.spec->args) cs.argv.push_back(a);
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string entry = *e;
      const std::string key = entry.substr(0, entry.find('='));
      if (c.spec->env.count(key) != 0) continue;
      if (key == "LCM_DEFAULT_URL" && !spec.lcm_url.empty()) continue;
      cs.env.push_back(entry);
    }
    for (const auto& [k, v] : c.spec->env) cs.env.push_back(k + "=" + v);
    if (!spec.lcm_url.empty()) cs.env.push_back("LCM_DEFAULT_URL=" + spec.lcm_url);
    cs.own_group = true;             // stop signals reach its whole tree
    cs.death_signal = SIGKILL;       // dies with us, even if we are SIGKILLed
    cs.stdin_null = true;
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0) {
      say("%s: pipe failed: %s", c.spec->name.c_str(), std::strerror(errno));
      return false;
    }
    cs.output_fd = fds[1];
    pid_t pid = -1;
    try {
      pid = spawn_child(cs);
    } catch (const std::exception& e) {
      say("%s: %s", c.spec->name.c_str(), e.what());
      close(fds[0]);
      close(fds[1]);
      return false;
    }
    close(fds[1]);
    fcntl(fds[0], F_SETFL, O_NONBLOCK);
    c.pid = pid;
    c.out_fd = fds[0];
    c.state = ChildState::kRunning;
    c.started_us = now_us();
    c.ever_started = true;
    c.ready = c.spec->ready_channel.empty();
    c.ready_deadline_us = c.started_us + static_cast<int64_t>(c.spec->ready_timeout_s * 1e6);
    std::string cmdline = c.resolved;
    for (const auto& a : c.spec->args) cmdline += " " + a;
    say("started %s (pid %d): %s", c.spec->name.c_str(), static_cast<int>(pid), cmdline.c_str());
    return true;
  }

  void emit_line(Child& c, const std::string& line) {
    std::fprintf(options.out, "[%s] %s\n", c.spec->name.c_str(), line.c_str());
    if (c.log != nullptr) {
      std::fprintf(c.log, "%s\n", line.c_str());
      std::fflush(c.log);
    }
  }

  void drain(Child& c, bool final) {
    if (c.out_fd < 0) return;
    char buf[4096];
    for (;;) {
      const ssize_t n = read(c.out_fd, buf, sizeof buf);
      if (n > 0) {
        c.partial.append(buf, static_cast<size_t>(n));
        size_t pos;
        while ((pos = c.partial.find('\n')) != std::string::npos) {
          emit_line(c, c.partial.substr(0, pos));
          c.partial.erase(0, pos + 1);
        }
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      break;
    }
    std::fflush(options.out);
    if (final) {
      if (!c.partial.empty()) emit_line(c, c.partial);
      c.partial.clear();
      close(c.out_fd);
      c.out_fd = -1;
    }
  }

  bool deps_ready(const Child& c) const {
    for (const auto& dep : c.spec->after)
      for (const auto& other : children)
        if (other.spec->name == dep && !(other.ever_started && (other.ready || other.state == ChildState::kDone)))
          return false;
    return true;
  }

  void begin_stop(int code) {
    if (stopping) return;
    stopping = true;
    exit_code = std::max(exit_code, code);
    stop_index = static_cast<int>(children.size()) - 1;
    stop_step = 0;
    for (auto& c : children)
      if (c.state == ChildState::kPending || c.state == ChildState::kBackoff) c.state = ChildState::kDone;
  }

  void on_exit(Child& c, int status) {
    drain(c, true);
    const bool failed = !(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    const int64_t ran_us = now_us() - c.started_us;
    if (WIFEXITED(status)) say("%s (pid %d) exited with code %d", c.spec->name.c_str(), c.pid, WEXITSTATUS(status));
    else if (WIFSIGNALED(status)) say("%s (pid %d) killed by signal %d (%s)", c.spec->name.c_str(), c.pid, WTERMSIG(status), strsignal(WTERMSIG(status)));
    c.pid = -1;
    if (stopping) {
      c.state = ChildState::kDone;
      return;
    }
    const RestartPolicy policy = c.spec->restart;
    const bool wants_restart = policy == RestartPolicy::kAlways || (policy == RestartPolicy::kOnFailure && failed);
    if (!wants_restart) {
      c.state = failed ? ChildState::kFailed : ChildState::kDone;
      if (failed) {
        say("%s failed and may not be restarted (restart = %s): stopping the stack", c.spec->name.c_str(),
            restart_policy_name(policy));
        begin_stop(1);
      }
      return;
    }
    if (ran_us >= static_cast<int64_t>(spec.backoff_reset_s * 1e6)) c.consecutive_restarts = 0;
    if (c.consecutive_restarts >= c.spec->max_restarts) {
      c.state = ChildState::kFailed;
      say("%s gave up after %d restarts: stopping the stack", c.spec->name.c_str(), c.consecutive_restarts);
      begin_stop(1);
      return;
    }
    const double delay = std::min(spec.backoff_max_s, spec.backoff_initial_s * std::pow(2.0, c.consecutive_restarts));
    ++c.consecutive_restarts;
    c.state = ChildState::kBackoff;
    c.ready = false;
    c.restart_at_us = now_us() + static_cast<int64_t>(delay * 1e6);
    say("restarting %s in %.2f s (restart %d of %d)", c.spec->name.c_str(), delay, c.consecutive_restarts,
        c.spec->max_restarts);
  }

  void reap() {
    for (;;) {
      // Peek first (WNOWAIT): while the exited child is a zombie its pid, and so its process
      // group id, cannot be reused, so killing the group's stragglers cannot hit a stranger.
      siginfo_t info{};
      if (waitid(P_ALL, 0, &info, WEXITED | WNOHANG | WNOWAIT) != 0 || info.si_pid == 0) return;
      const pid_t pid = info.si_pid;
      kill(-pid, SIGKILL);
      int status = 0;
      if (waitpid(pid, &status, 0) != pid) return;
      for (auto& c : children)
        if (c.pid == pid) on_exit(c, status);
    }
  }

  void handle_signals() {
    signalfd_siginfo info{};
    while (read(signal_fd, &info, sizeof info) == static_cast<ssize_t>(sizeof info)) {
      if (info.ssi_signo == SIGCHLD) continue;  // reaped below
      if (!stopping) say("received %s: stopping the stack", strsignal(static_cast<int>(info.ssi_signo)));
      begin_stop(0);
    }
    reap();
  }

  /// Advance the reverse-order shutdown: one process at a time, SIGINT -> SIGTERM -> SIGKILL.
  void advance_stop() {
    while (stop_index >= 0) {
      Child& c = children[static_cast<size_t>(stop_index)];
      if (c.pid < 0) {
        --stop_index;
        stop_step = 0;
        continue;
      }
      const int64_t t = now_us();
      if (stop_step > 0 && t < stop_deadline_us) return;
      static const int kSignals[] = {SIGINT, SIGTERM, SIGKILL};
      if (stop_step >= 3) {  // SIGKILL cannot be ignored; wait for the reap
        stop_deadline_us = t + 100000;
        return;
      }
      const int sig = kSignals[stop_step];
      say("stopping %s (pid %d) with %s", c.spec->name.c_str(), c.pid, strsignal(sig));
      kill(-c.pid, sig);  // the whole process group
      ++stop_step;
      stop_deadline_us = t + static_cast<int64_t>(spec.stop_timeout_s * 1e6);
      return;
    }
  }

  void start_what_can_start() {
    const int64_t t = now_us();
    for (auto& c : children) {
      if (stopping) return;
      if (c.state == ChildState::kBackoff && t >= c.restart_at_us) {
        if (!spawn(c)) begin_stop(1);
        continue;
      }
      if (c.state == ChildState::kPending) {
        if (!deps_ready(c)) return;  // keep start order: later processes wait too
        if (!spawn(c)) begin_stop(1);
      }
    }
  }

  void check_ready_timeouts() {
    const int64_t t = now_us();
    for (auto& c : children) {
      if (c.state == ChildState::kRunning && !c.ready && t > c.ready_deadline_us) {
        say("%s not ready: nothing heard on %s within %.1f s: stopping the stack", c.spec->name.c_str(),
            c.spec->ready_channel.c_str(), c.spec->ready_timeout_s);
        begin_stop(1);
        return;
      }
    }
  }

  bool all_ended() const {
    for (const auto& c : children)
      if (c.state == ChildState::kRunning || c.state == ChildState::kPending || c.state == ChildState::kBackoff)
        return false;
    return true;
  }

  int run() {
    setup();
    say("launching '%s' from %s (%zu processes)", spec.name.c_str(), spec.file.c_str(), children.size());
    for (;;) {
      if (!stopping) {
        start_what_can_start();
        check_ready_timeouts();
      } else {
        advance_stop();
      }
      if (all_ended() && (!stopping || stop_index < 0)) break;

      std::vector<pollfd> fds;
      fds.push_back({signal_fd, POLLIN, 0});
      const int lcm_fd = lcm != nullptr ? lcm_get_fileno(lcm) : -1;
      if (lcm_fd >= 0) fds.push_back({lcm_fd, POLLIN, 0});
      std::vector<Child*> owners;
      for (auto& c : children)
        if (c.out_fd >= 0) {
          fds.push_back({c.out_fd, POLLIN, 0});
          owners.push_back(&c);
        }
      const int rc = poll(fds.data(), fds.size(), 50);
      if (rc < 0 && errno != EINTR) throw LaunchError(std::string("poll: ") + std::strerror(errno));
      size_t k = 1;
      if (lcm_fd >= 0) {
        // Everything pending (the health watch hears 1 kHz channels), bounded per turn.
        if (fds[k].revents & POLLIN)
          for (int i = 0; i < 5000 && lcm_handle_timeout(lcm, 0) > 0; ++i) {
          }
        ++k;
      }
      for (size_t i = 0; i < owners.size(); ++i, ++k)
        if (fds[k].revents & (POLLIN | POLLHUP)) drain(*owners[i], false);
      handle_signals();
      health_tick();
    }
    for (auto& c : children)
      if (c.state == ChildState::kFailed) exit_code = 1;
    say("stack '%s' stopped (exit code %d)", spec.name.c_str(), exit_code);
    teardown();
    return exit_code;
  }
};

Supervisor::Supervisor(LaunchSpec spec, SupervisorOptions options) : impl_(std::make_unique<Impl>()) {
  impl_->spec = std::move(spec);
  impl_->options = std::move(options);
}
Supervisor::~Supervisor() = default;
int Supervisor::run() { return impl_->run(); }

}  // namespace gap::tools
