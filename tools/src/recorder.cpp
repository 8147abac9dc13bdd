#include "gap/tools/recorder.hpp"

#include <fcntl.h>
#include <lcm/lcm.h>
#include <lcm/eventlog.h>
#include <poll.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <regex>
#include <stdexcept>

#include "gap/common/app.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"

namespace gap::tools {

std::string record_file_name(const std::string& dir, const std::string& name, std::time_t when) {
  tm local{};
  localtime_r(&when, &local);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y-%m-%d-%H-%M-%S", &local);
  return (std::filesystem::path(dir) / (name + "-" + stamp + ".lcmlog")).string();
}

std::vector<std::string> logger_command(const RecordOptions& o, const std::string& file) {
  std::vector<std::string> cmd{o.logger, "--lcm-url=" + o.lcm_url, "-q"};
  if (!o.channels.empty()) cmd.push_back("--channel=" + o.channels);
  if (o.invert_channels) cmd.push_back("--invert-channels");
  if (o.split_mb > 0.0) {
    cmd.push_back("-i");
    cmd.push_back("--split-mb=" + std::to_string(o.split_mb));
  }
  cmd.push_back(file);
  return cmd;
}

LogTail check_log_tail(const std::string& path, bool cut_partial_tail) {
  LogTail t;
  const int fd = ::open(path.c_str(), cut_partial_tail ? O_RDWR : O_RDONLY | O_CLOEXEC);
  if (fd < 0) return t;
  struct stat st {};
  if (fstat(fd, &st) != 0) {
    ::close(fd);
    return t;
  }
  t.opened = true;
  const uint64_t size = static_cast<uint64_t>(st.st_size);
  // Walk the event headers (big-endian: sync u32, event number i64, timestamp i64, channel
  // length i32, data length i32, channel, data) without reading the payloads.
  auto be32 = [](const unsigned char* b) {
    return (uint32_t{b[0]} << 24) | (uint32_t{b[1]} << 16) | (uint32_t{b[2]} << 8) | uint32_t{b[3]};
  };
  uint64_t pos = 0;
  constexpr uint64_t kHeader = 28;
  bool incomplete = false;
  while (pos < size) {
    unsigned char h[kHeader];
    const uint64_t have = std::min<uint64_t>(kHeader, size - pos);
    if (pread(fd, h, have, static_cast<off_t>(pos)) != static_cast<ssize_t>(have)) break;
    if (have >= 4 && be32(h) != 0xEDA1DA01u) break;  // damage, not a partial tail: leave it
    if (have < kHeader) {
      incomplete = true;
      break;
    }
    const uint32_t channel_len = be32(h + 20), data_len = be32(h + 24);
    if (channel_len > 255 || data_len > (1u << 31)) break;
    const uint64_t end = pos + kHeader + channel_len + data_len;
    if (end > size) {
      incomplete = true;
      break;
    }
    ++t.events;
    pos = end;
  }
  t.complete_bytes = pos;
  t.tail_bytes = incomplete ? size - pos : 0;
  t.damaged = !incomplete && pos < size;
  if (incomplete && cut_partial_tail && ftruncate(fd, static_cast<off_t>(pos)) == 0) t.cut = true;
  ::close(fd);
  return t;
}

namespace {

struct ChannelCount {
  uint64_t total = 0;
  uint64_t window = 0;
  uint64_t bytes = 0;
};

void count_message(const lcm_recv_buf_t* rbuf, const char* channel, void* user) {
  auto* counts = static_cast<std::map<std::string, ChannelCount>*>(user);
  ChannelCount& c = (*counts)[channel];
  ++c.total;
  ++c.window;
  c.bytes += rbuf->data_size;
}

// `final_table`: rates are each channel's total over the whole recording (a last window that
// began just after a periodic report is a few ms long, and one message in it read as 2 kHz).
void print_summary(const std::map<std::string, ChannelCount>& counts, double seconds, const std::string& file,
                   bool final_table) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(file, ec);
  std::printf("gap-record: %s (%.1f MB)%s %.1f s\n", file.c_str(), ec ? 0.0 : static_cast<double>(size) / 1e6,
              final_table ? " total, rates over" : ", rates over the last", seconds);
  for (const auto& [channel, c] : counts) {
    const uint64_t n = final_table ? c.total : c.window;
    std::printf("  %-16s %8.1f Hz  %10llu msgs  %9.1f MB\n", channel.c_str(),
                seconds > 0 ? static_cast<double>(n) / seconds : 0.0, static_cast<unsigned long long>(c.total),
                static_cast<double>(c.bytes) / 1e6);
  }
  std::fflush(stdout);
}

uint64_t free_bytes(const std::string& dir) {
  struct statvfs v {};
  if (statvfs(dir.c_str(), &v) != 0) return UINT64_MAX;
  return static_cast<uint64_t>(v.f_bavail) * v.f_frsize;
}

}  // namespace

namespace {

// The built-in logger: one LCM subscription with a deep queue, events written by liblcm's own
// eventlog writer (the lcm-logger file format). Why not lcm-logger: its subscription keeps
// liblcm's default queue of 30 messages, about 15 ms of ARM_STATE + ARM_COMMAND at 1 kHz, so
// any longer scheduling hiccup of the logger or a publisher's burst loses messages (gap-soak
// measured thousands per minute on a loaded 2-core machine).
struct Writer {
  lcm_eventlog_t* log = nullptr;
  std::string base, current;
  int part = 0;
  double split_bytes = 0.0;
  uint64_t bytes = 0;
  const std::regex* filter = nullptr;
  bool invert = false;
  int error = 0;  // errno of the first failed write
  std::map<std::string, ChannelCount>* counts = nullptr;
};

void write_message(const lcm_recv_buf_t* rbuf, const char* channel, void* user) {
  auto* w = static_cast<Writer*>(user);
  if (w->filter != nullptr && std::regex_match(channel, *w->filter) == w->invert) return;
  ChannelCount& c = (*w->counts)[channel];
  ++c.total;
  ++c.window;
  c.bytes += rbuf->data_size;
  if (w->error != 0 || w->log == nullptr) return;
  if (w->split_bytes > 0 && static_cast<double>(w->bytes) >= w->split_bytes) {
    lcm_eventlog_destroy(w->log);
    char suffix[16];
    std::snprintf(suffix, sizeof suffix, ".%02d", ++w->part);
    w->current = w->base + suffix;
    w->log = lcm_eventlog_create(w->current.c_str(), "w");
    w->bytes = 0;
    if (w->log == nullptr) {
      w->error = errno != 0 ? errno : EIO;
      return;
    }
  }
  lcm_eventlog_event_t ev{};
  ev.timestamp = rbuf->recv_utime;
  ev.channellen = static_cast<int32_t>(std::strlen(channel));
  ev.datalen = static_cast<int32_t>(rbuf->data_size);
  ev.channel = const_cast<char*>(channel);
  ev.data = rbuf->data;
  errno = 0;
  if (lcm_eventlog_write_event(w->log, &ev) != 0) w->error = errno != 0 ? errno : EIO;
  w->bytes += 28u + static_cast<uint64_t>(ev.channellen) + rbuf->data_size;
}

}  // namespace

static int run_builtin(const RecordOptions& o, const std::string& file) {
  std::map<std::string, ChannelCount> counts;
  Writer w;
  w.base = w.current = file;
  w.split_bytes = o.split_mb * 1e6;
  w.counts = &counts;
  std::regex filter;
  if (!o.channels.empty()) {
    try {
      filter = std::regex(o.channels);
    } catch (const std::regex_error& e) {
      std::fprintf(stderr, "gap-record: --channels '%s' is not a regular expression: %s\n", o.channels.c_str(), e.what());
      return 2;
    }
    w.filter = &filter;
    w.invert = o.invert_channels;
  }
  lcm_t* lcm = lcm_create(o.lcm_url.c_str());
  if (lcm == nullptr) {
    std::fprintf(stderr, "gap-record: cannot open LCM on %s\n", o.lcm_url.c_str());
    return 1;
  }
  w.log = lcm_eventlog_create(file.c_str(), "w");
  if (w.log == nullptr) {
    std::fprintf(stderr, "gap-record: cannot create %s: %s\n", file.c_str(), std::strerror(errno));
    lcm_destroy(lcm);
    return 1;
  }
  lcm_subscription_t* sub = lcm_subscribe(lcm, ".*", &write_message, &w);
  // Deep enough for seconds of a stalled disk or scheduler at full rate; beyond it liblcm drops.
  lcm_subscription_set_queue_capacity(sub, 1 << 18);
  std::printf("gap-record: recording %s of %s into %s\n",
              o.channels.empty() ? "all channels" : ((o.invert_channels ? "channels not matching " : "channels matching ") + o.channels).c_str(),
              o.lcm_url.c_str(), file.c_str());
  std::fflush(stdout);
  const int64_t start = monotonic_us();
  int64_t last_report = start, last_flush = start;
  while (!stop_requested() && !(o.duration_s > 0 && monotonic_us() - start > static_cast<int64_t>(o.duration_s * 1e6))) {
    pollfd pfd{lcm_get_fileno(lcm), POLLIN, 0};
    if (poll(&pfd, 1, 50) > 0) lcm_handle(lcm);
    const int64_t t = monotonic_us();
    // Flushed every 100 ms: a SIGKILL loses at most that much, and the file ends in complete
    // events or a cut last one (readers such as gap::trainer::LogReader stop before it).
    if (w.error == 0 && w.log != nullptr && t - last_flush > 100000) {
      errno = 0;
      if (std::fflush(w.log->f) != 0) w.error = errno != 0 ? errno : EIO;
      last_flush = t;
    }
    if (w.error != 0) break;
    if (o.report_s > 0 && t - last_report > static_cast<int64_t>(o.report_s * 1e6)) {
      print_summary(counts, static_cast<double>(t - last_report) / 1e6, w.current, false);
      for (auto& [ch, c] : counts) c.window = 0;
      last_report = t;
    }
  }
  lcm_destroy(lcm);
  if (w.log != nullptr) {
    errno = 0;
    if (std::fflush(w.log->f) != 0 && w.error == 0) w.error = errno != 0 ? errno : EIO;
    lcm_eventlog_destroy(w.log);
  }
  print_summary(counts, static_cast<double>(monotonic_us() - start) / 1e6, w.current, true);
  if (w.error == 0) return 0;
  // A failed write (a full disk): cut the half-written last event, say what is left.
  const LogTail tail = check_log_tail(w.current, true);
  const uint64_t free_now = free_bytes(o.dir);
  const bool full = w.error == ENOSPC || free_now < (1u << 20);
  std::fprintf(stderr, "gap-record: error: writing %s failed (%s)%s; it holds %llu complete events%s\n", w.current.c_str(),
               std::strerror(w.error),
               full ? (", the disk is full (" + std::to_string(free_now) + " bytes free in " + o.dir + ")").c_str() : "",
               static_cast<unsigned long long>(tail.events),
               tail.cut ? (", a partial last event (" + std::to_string(tail.tail_bytes) + " bytes) cut off").c_str()
               : tail.damaged ? ", damaged after them" : "");
  return 1;
}

int run_recorder(const RecordOptions& o) {
  // A directory we cannot write to is a usage error: one line, exit 2, before lcm-logger.
  std::error_code ec;
  std::filesystem::create_directories(o.dir, ec);
  if (ec || access(o.dir.c_str(), W_OK) != 0) {
    std::fprintf(stderr, "gap-record: cannot write to the log directory '%s': %s\n", o.dir.c_str(),
                 ec ? ec.message().c_str() : std::strerror(errno));
    return 2;
  }
  const std::string file = record_file_name(o.dir, o.name, std::time(nullptr));
  install_stop_signal_handlers();
  if (!o.external_logger) return run_builtin(o, file);
  const std::vector<std::string> cmd = logger_command(o, file);
  ChildSpec spec;
  spec.argv = cmd;
  spec.death_signal = SIGTERM;  // lcm-logger flushes and exits on SIGTERM
  ChildProcess logger(spec);
  std::string cmdline;
  for (const auto& s : cmd) cmdline += (cmdline.empty() ? "" : " ") + s;
  std::printf("gap-record: recording %s of %s into %s\n  (%s)\n",
              o.channels.empty() ? "all channels" : ((o.invert_channels ? "channels not matching " : "channels matching ") + o.channels).c_str(),
              o.lcm_url.c_str(), file.c_str(), cmdline.c_str());
  std::fflush(stdout);

  std::map<std::string, ChannelCount> counts;
  lcm_t* lcm = lcm_create(o.lcm_url.c_str());
  if (lcm != nullptr) lcm_subscribe(lcm, o.channels.empty() || o.invert_channels ? ".*" : o.channels.c_str(), &count_message, &counts);
  const int64_t start = monotonic_us();
  int64_t last_report = start;
  while (logger.poll() < 0) {
    if (stop_requested() || (o.duration_s > 0 && monotonic_us() - start > static_cast<int64_t>(o.duration_s * 1e6))) {
      logger.signal(SIGINT);  // it closes the log; waited for below, however long the flush takes
      break;
    }
    if (lcm != nullptr) {
      pollfd pfd{lcm_get_fileno(lcm), POLLIN, 0};
      if (poll(&pfd, 1, 100) > 0) lcm_handle(lcm);
    } else {
      usleep(100000);
    }
    const int64_t t = monotonic_us();
    if (o.report_s > 0 && t - last_report > static_cast<int64_t>(o.report_s * 1e6)) {
      print_summary(counts, static_cast<double>(t - last_report) / 1e6, file, false);
      for (auto& [ch, c] : counts) c.window = 0;
      last_report = t;
    }
  }
  const bool stop_asked = stop_requested() || (o.duration_s > 0 && monotonic_us() - start > static_cast<int64_t>(o.duration_s * 1e6));
  const int code = logger.wait();
  if (code == 127) std::fprintf(stderr, "gap-record: cannot execute lcm-logger (install liblcm-bin)\n");
  const int status = logger.wait_status();
  print_summary(counts, static_cast<double>(monotonic_us() - start) / 1e6, file, true);
  if (lcm != nullptr) lcm_destroy(lcm);
  if (code != 0 && code != 127 && !stop_asked) {
    // lcm-logger gave up by itself (it says why on stderr, e.g. "No space left on device").
    // Cut a half-written last event so that every reader gets the log to its last complete
    // event, and say in one line what happened and what is left.
    const uint64_t free_now = free_bytes(o.dir);
    const LogTail tail = check_log_tail(file, true);
    const bool full = free_now < (1u << 20);
    std::fprintf(stderr, "gap-record: error: lcm-logger stopped (exit code %d)%s; %s: %llu complete events%s\n", code,
                 full ? (", the disk is full (" + std::to_string(free_now) + " bytes free in " + o.dir + ")").c_str() : "",
                 file.c_str(), static_cast<unsigned long long>(tail.events),
                 tail.cut ? (", a partial last event (" + std::to_string(tail.tail_bytes) + " bytes) cut off").c_str()
                 : tail.damaged ? ", damaged after them" : "");
    return 1;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  // lcm-logger ends on our SIGINT by exiting; a signal death after our request is a clean stop.
  return WIFSIGNALED(status) && WTERMSIG(status) == SIGINT ? 0 : 1;
}

}  // namespace gap::tools
