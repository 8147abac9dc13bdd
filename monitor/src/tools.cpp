#include "gap/monitor/tools.hpp"

#include <lcm/lcm-cpp.hpp>
#include <poll.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <functional>
#include <map>
#include <stdexcept>

#include "gap/common/app.hpp"
#include "gap/common/clock.hpp"
#include "gap/monitor/bus_monitor.hpp"
#include "gap/monitor/channel_stats.hpp"
#include "gap/monitor/decode.hpp"

namespace gap::monitor {

namespace {

/// One LCM subscription with a raw callback, pumped from the caller's thread.
class Listener {
 public:
  using Callback = std::function<void(const std::string& channel, const void* data, int size)>;
  Listener(const std::string& url, const std::string& channel, Callback cb) : lcm_(url), cb_(std::move(cb)) {
    if (!lcm_.good()) throw std::runtime_error("cannot open LCM at " + url);
    sub_ = lcm_.subscribe(channel, &Listener::on_raw, this);
    // LCM drops the newest messages when a subscription's queue is full: room for a few seconds of a stack.
    if (sub_ != nullptr) sub_->setQueueCapacity(5000);
  }
  ~Listener() {
    if (sub_ != nullptr) lcm_.unsubscribe(sub_);
  }
  /// Handle messages until `until_us` (monotonic) or a stop request.
  void pump_until(int64_t until_us) {
    for (;;) {
      const int64_t left_us = until_us - monotonic_us();
      if (left_us <= 0 || stop_requested()) return;
      pollfd fd{lcm_.getFileno(), POLLIN, 0};
      const int rc = poll(&fd, 1, static_cast<int>(std::min<int64_t>(left_us / 1000 + 1, 100)));
      if (rc > 0 && (fd.revents & POLLIN) != 0) {
        // Everything pending, then back to the clock.
        for (int i = 0; i < 10000 && lcm_.handleTimeout(0) > 0; ++i) {
        }
      }
    }
  }

 private:
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    cb_(channel, rbuf->data, static_cast<int>(rbuf->data_size));
  }
  lcm::LCM lcm_;
  Callback cb_;
  lcm::Subscription* sub_ = nullptr;
};

void print_hints(const std::string& url, const char* who) {
  for (const auto& h : quiet_hints(url)) std::fprintf(stderr, "%s: %s\n", who, h.c_str());
}

/// Non-canonical, no-echo stdin for the 'q' key, restored on destruction.
class RawKeys {
 public:
  RawKeys() {
    if (isatty(STDIN_FILENO) == 0 || tcgetattr(STDIN_FILENO, &old_) != 0) return;
    termios t = old_;
    t.c_lflag &= ~static_cast<tcflag_t>(ICANON | ECHO);
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    active_ = tcsetattr(STDIN_FILENO, TCSANOW, &t) == 0;
  }
  ~RawKeys() {
    if (active_) tcsetattr(STDIN_FILENO, TCSANOW, &old_);
  }
  RawKeys(const RawKeys&) = delete;
  RawKeys& operator=(const RawKeys&) = delete;
  bool quit_pressed() {
    if (!active_) return false;
    char c = 0;
    while (read(STDIN_FILENO, &c, 1) == 1)
      if (c == 'q' || c == 'Q') return true;
    return false;
  }

 private:
  termios old_{};
  bool active_ = false;
};

int terminal_width() {
  winsize ws{};
  if (ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0) return ws.ws_col;
  return 160;
}

}  // namespace

int run_top(const TopOptions& o) {
  install_stop_signal_handlers();
  MonitorOptions mo;
  mo.window_s = o.window_s;
  mo.arm_state_stale_s = o.arm_state_stale_ms * 1e-3;
  BusMonitor monitor(mo, monotonic_us());
  Listener listener(o.url, ".*", [&](const std::string& c, const void* d, int n) { monitor.on_message(c, d, n, monotonic_us()); });
  const int64_t start = monotonic_us();

  if (o.once) {
    const double listen_s = o.duration_s > 0 ? o.duration_s : 3.0;
    listener.pump_until(start + static_cast<int64_t>(listen_s * 1e6));
    Snapshot s = monitor.snapshot(monotonic_us());
    s.wall_us = wall_us();
    if (o.json) {
      std::printf("%s\n", to_json(s, o.url).dump(2).c_str());
    } else {
      RenderOptions ro;
      ro.url = o.url;
      ro.color = o.color;
      ro.width = 0;
      for (const auto& line : render(s, ro)) std::printf("%s\n", line.c_str());
    }
    std::fflush(stdout);
    if (s.total_messages == 0) {
      if (o.json) print_hints(o.url, "gap-top");
      return 1;
    }
    return 0;
  }

  RawKeys keys;
  // The alternate screen keeps the user's scrollback; the cursor hides while we redraw.
  std::printf("\033[?1049h\033[?25l");
  const int64_t period_us = static_cast<int64_t>(1e6 / std::max(0.1, o.refresh_hz));
  int64_t next = start;
  while (!stop_requested()) {
    listener.pump_until(next);
    if (stop_requested() || keys.quit_pressed()) break;
    const int64_t now = monotonic_us();
    if (o.duration_s > 0 && now - start >= static_cast<int64_t>(o.duration_s * 1e6)) break;
    Snapshot s = monitor.snapshot(now);
    s.wall_us = wall_us();
    RenderOptions ro;
    ro.url = o.url;
    ro.color = o.color;
    ro.width = terminal_width();
    std::string frame = "\033[H";
    for (const auto& line : render(s, ro)) frame += line + "\033[K\n";
    frame += "\nq or Ctrl-C quits\033[K\n\033[J";
    std::fwrite(frame.data(), 1, frame.size(), stdout);
    std::fflush(stdout);
    next = std::max(next + period_us, now + period_us / 4);
  }
  std::printf("\033[?25h\033[?1049l");
  std::fflush(stdout);
  return 0;
}

int run_echo(const EchoOptions& o) {
  install_stop_signal_handlers();
  int64_t printed = 0;
  Listener listener(o.url, o.channel, [&](const std::string& c, const void* d, int n) {
    if (o.count > 0 && printed >= o.count) return;
    nlohmann::json msg;
    const DecodeStatus st = decode_to_json(d, n, &msg);
    const char* type = type_name_of(d, n);
    if (o.text) {
      std::printf("--- %s (%s, %d bytes)\n", c.c_str(), type != nullptr ? type : "unknown type", n);
      if (st == DecodeStatus::kOk) std::fputs(json_to_text(msg, 2).c_str(), stdout);
      else if (st == DecodeStatus::kFailed) std::printf("  (does not decode as %s)\n", type);
      else std::printf("  (fingerprint %s is none of gap's types)\n", fingerprint_hex(d, n).c_str());
    } else {
      nlohmann::json line = {{"channel", c},
                             {"recv_utime", wall_us()},
                             {"size", n},
                             {"type", type != nullptr ? nlohmann::json(type) : nlohmann::json(nullptr)},
                             {"status", st == DecodeStatus::kOk ? "ok" : st == DecodeStatus::kFailed ? "decode_failed" : "unknown_type"}};
      if (st == DecodeStatus::kOk) line["msg"] = std::move(msg);
      if (st == DecodeStatus::kUnknownType) line["fingerprint"] = fingerprint_hex(d, n);
      std::printf("%s\n", line.dump().c_str());
    }
    std::fflush(stdout);
    ++printed;
  });
  const int64_t start = monotonic_us();
  const int64_t end = o.duration_s > 0 ? start + static_cast<int64_t>(o.duration_s * 1e6) : INT64_MAX;
  bool hinted = false;
  while (!stop_requested() && (o.count == 0 || printed < o.count) && monotonic_us() < end) {
    listener.pump_until(std::min(end, monotonic_us() + 200000));
    if (!hinted && printed == 0 && monotonic_us() - start > 5000000) {
      std::fprintf(stderr, "gap-echo: nothing on '%s' after 5 s\n", o.channel.c_str());
      print_hints(o.url, "gap-echo");
      hinted = true;
    }
  }
  if (o.duration_s > 0 && !stop_requested() && (o.count > 0 ? printed < o.count : printed == 0)) return 1;
  return 0;
}

int run_hz(const HzOptions& o) {
  install_stop_signal_handlers();
  const int64_t start = monotonic_us();
  // Ring sized for the window at up to 5 kHz.
  const auto capacity = static_cast<size_t>(std::clamp(o.window_s * 5000.0, 1000.0, 2e6));
  std::map<std::string, ChannelStats> stats;
  Listener listener(o.url, o.channel, [&](const std::string& c, const void* d, int n) {
    auto it = stats.find(c);
    if (it == stats.end()) it = stats.emplace(c, ChannelStats(capacity)).first;
    int64_t seq = 0;
    const bool has_seq = peek_seq(d, n, &seq);
    it->second.on_message(monotonic_us(), has_seq, seq);
  });
  const int64_t end = o.duration_s > 0 ? start + static_cast<int64_t>(o.duration_s * 1e6) : INT64_MAX;
  const auto report_us = static_cast<int64_t>(std::max(0.05, o.report_s) * 1e6);
  int64_t next = start + report_us;
  bool hinted = false;
  while (!stop_requested()) {
    listener.pump_until(std::min(next, end));
    const int64_t now = monotonic_us();
    if (stop_requested()) break;
    if (now >= next) {
      next += report_us;
      for (const auto& [c, s] : stats) {
        const IntervalStats iv = s.intervals(now, o.window_s);
        const double rate = s.rate_hz(now, o.window_s, start);
        const int64_t n = s.count_in_window(now, o.window_s);
        if (o.json) {
          nlohmann::json j = {{"channel", c},
                              {"rate_hz", rate},
                              {"in_window", n},
                              {"window_s", std::min(o.window_s, static_cast<double>(now - start) * 1e-6)},
                              {"min_ms", iv.min_s * 1e3},
                              {"max_ms", iv.max_s * 1e3},
                              {"mean_ms", iv.mean_s * 1e3},
                              {"std_ms", iv.std_s * 1e3},
                              {"count", s.count()},
                              {"drops", s.drops()},
                              {"age_ms", s.age_s(now) * 1e3}};
          std::printf("%s\n", j.dump().c_str());
        } else {
          std::printf("%s: %.3f Hz  min %.3f ms  max %.3f ms  std %.3f ms  window %lld msgs / %.1f s  drops %lld\n",
                      c.c_str(), rate, iv.min_s * 1e3, iv.max_s * 1e3, iv.std_s * 1e3, static_cast<long long>(n),
                      std::min(o.window_s, static_cast<double>(now - start) * 1e-6), static_cast<long long>(s.drops()));
        }
      }
      if (stats.empty() && !hinted && now - start > 5000000) {
        std::fprintf(stderr, "gap-hz: nothing on '%s' after 5 s\n", o.channel.c_str());
        print_hints(o.url, "gap-hz");
        hinted = true;
      }
      std::fflush(stdout);
    }
    if (now >= end) break;
  }
  return o.duration_s > 0 && !stop_requested() && stats.empty() ? 1 : 0;
}

}  // namespace gap::monitor
