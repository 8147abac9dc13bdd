#include "gap/tools/recorder.hpp"

#include <lcm/lcm.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <map>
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

void print_summary(const std::map<std::string, ChannelCount>& counts, double window_s, const std::string& file) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(file, ec);
  std::printf("gap-record: %s (%.1f MB)\n", file.c_str(), ec ? 0.0 : static_cast<double>(size) / 1e6);
  for (const auto& [channel, c] : counts)
    std::printf("  %-16s %8.1f Hz  %10llu msgs  %9.1f MB\n", channel.c_str(),
                window_s > 0 ? static_cast<double>(c.window) / window_s : 0.0,
                static_cast<unsigned long long>(c.total), static_cast<double>(c.bytes) / 1e6);
  std::fflush(stdout);
}

}  // namespace

int run_recorder(const RecordOptions& o) {
  std::filesystem::create_directories(o.dir);
  const std::string file = record_file_name(o.dir, o.name, std::time(nullptr));
  const std::vector<std::string> cmd = logger_command(o, file);
  install_stop_signal_handlers();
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
      print_summary(counts, static_cast<double>(t - last_report) / 1e6, file);
      for (auto& [ch, c] : counts) c.window = 0;
      last_report = t;
    }
  }
  const int code = logger.wait();
  if (code == 127) std::fprintf(stderr, "gap-record: cannot execute lcm-logger (install liblcm-bin)\n");
  const int status = logger.wait_status();
  print_summary(counts, static_cast<double>(monotonic_us() - last_report) / 1e6, file);
  if (lcm != nullptr) lcm_destroy(lcm);
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  // lcm-logger ends on our SIGINT by exiting; a signal death after our request is a clean stop.
  return WIFSIGNALED(status) && WTERMSIG(status) == SIGINT ? 0 : 1;
}

}  // namespace gap::tools
