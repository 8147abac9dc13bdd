#include "gap/soak/soak.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "gap/common/app.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/config.hpp"
#include "gap/common/robot_model.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/trainer/lcm_log.hpp"

extern char** environ;

namespace gap::soak {

namespace fs = std::filesystem;

namespace {

const std::vector<std::string> kProcesses{"sim", "servo", "expert", "record"};

double now_s() { return static_cast<double>(gap::monotonic_us()) * 1e-6; }

void sleep_s(double s) {
  if (s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(s));
}

std::string toml_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

std::string launch_file_text(const SoakOptions& o, const std::string& url, const std::string& rec_dir) {
  const std::string cfg = o.source_dir + "/config/";
  std::ostringstream t;
  // Restarts always (SIGTERM ends a process with 0), never giving up within a run, after a
  // fixed 3 s: long enough that the arm's at-rest check ends before a restarted source is back.
  t << "# Written by gap-soak for one run.\n[launch]\nname = \"soak\"\nlcm_url = " << toml_string(url)
    << "\nlog_dir = " << toml_string(o.out_dir + "/process-logs")
    << "\nbackoff_initial_s = 3.0\nbackoff_max_s = 3.0\nbackoff_reset_s = 1.0\n";
  auto proc = [&](const std::string& name, const std::string& cmd, const std::vector<std::string>& args,
                  const std::string& after, const std::string& ready) {
    t << "\n[[process]]\nname = \"" << name << "\"\ncommand = \"" << cmd << "\"\nargs = [";
    for (size_t i = 0; i < args.size(); ++i) t << (i ? ", " : "") << toml_string(args[i]);
    t << "]\nrestart = \"always\"\nmax_restarts = 1000\n";
    if (!after.empty()) t << "after = [\"" << after << "\"]\n";
    if (!ready.empty()) t << "ready_channel = \"" << ready << "\"\n";
  };
  proc("sim", "gap-sim",
       {"--config", cfg + "sim.toml", "--set", "sim.clock=\"realtime\"", "--set", "sim.auto_reset=true", "--set",
        std::string("camera.enabled=") + (o.cameras ? "true" : "false")},
       "", "ARM_STATE");
  proc("servo", "gap-servo", {"--config", cfg + "servo.toml"}, "sim", "SERVO_STATUS");
  proc("expert", "gap-expert", {"--config", cfg + "expert.toml"}, "servo", "");
  proc("record", "gap-record", {"--dir", rec_dir, "--name", "soak", "--report-s", "30"}, "servo", "");
  return t.str();
}

/// gap-launch's output: which process runs under which pid, how often each started, which
/// file each gap-record life writes.
class LaunchWatch {
 public:
  void line(const std::string& l) {
    static const std::regex started(R"(^\[launch\] started (\S+) \(pid (\d+)\))");
    static const std::regex ended(R"(^\[launch\] (\S+) \(pid (\d+)\) (exited|killed))");
    static const std::regex recording(R"(^\[record\] gap-record: recording .* into (\S+\.lcmlog))");
    std::smatch m;
    std::lock_guard<std::mutex> lock(mutex_);
    if (std::regex_search(l, m, started)) {
      pid_[m[1]] = std::stoi(m[2]);
      ++starts_[m[1]];
    } else if (std::regex_search(l, m, ended)) {
      if (pid_[m[1]] == std::stoi(m[2])) pid_[m[1]] = 0;
    } else if (std::regex_search(l, m, recording)) {
      record_files_.push_back(m[1]);
    }
    if (l.find("gave up") != std::string::npos || l.find("may not be restarted") != std::string::npos ||
        l.find("not ready") != std::string::npos)
      problems_.push_back(l);
  }
  int pid(const std::string& name) {
    std::lock_guard<std::mutex> lock(mutex_);
    return pid_[name];
  }
  int starts(const std::string& name) {
    std::lock_guard<std::mutex> lock(mutex_);
    return starts_[name];
  }
  std::vector<std::string> record_files() {
    std::lock_guard<std::mutex> lock(mutex_);
    return record_files_;
  }
  std::vector<std::string> problems() {
    std::lock_guard<std::mutex> lock(mutex_);
    return problems_;
  }

 private:
  std::mutex mutex_;
  std::map<std::string, int> pid_, starts_;
  std::vector<std::string> record_files_, problems_;
};

/// Processes whose environment carries this run's marker (every descendant of gap-launch
/// inherits it, whatever process group or session it moved to).
std::vector<std::pair<int, std::string>> marked_processes(const std::string& marker) {
  std::vector<std::pair<int, std::string>> found;
  DIR* d = opendir("/proc");
  if (d == nullptr) return found;
  const int self = getpid();
  while (dirent* e = readdir(d)) {
    char* end = nullptr;
    const long pid = std::strtol(e->d_name, &end, 10);
    if (end == e->d_name || *end != '\0' || pid == self) continue;
    std::ifstream env("/proc/" + std::string(e->d_name) + "/environ", std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(env)), std::istreambuf_iterator<char>());
    const bool has = text.rfind(marker + '\0', 0) == 0 || text.find('\0' + marker + '\0') != std::string::npos;
    if (!has) continue;
    std::ifstream comm("/proc/" + std::string(e->d_name) + "/comm");
    std::string name;
    std::getline(comm, name);
    found.emplace_back(static_cast<int>(pid), name);
  }
  closedir(d);
  return found;
}

struct RecorderLife {
  std::string file;
  bool frozen = false, killed = false, termed = false;
};

// Messages lost while the recorder itself was frozen (and in the burst right after) are the
// attack's doing; a gap is excused when the events around it straddle such a window.
constexpr int64_t kThawGraceUs = 2'000'000;

}  // namespace

std::vector<Fault> soak_schedule(const SoakOptions& o) {
  ScheduleOptions s = o.schedule;
  s.seed = o.seed;
  s.faults = o.max_faults;
  if (s.processes.empty()) s.processes = kProcesses;
  return make_schedule(s);
}

int run_soak(const SoakOptions& o) {
  if (o.out_dir.empty() || o.source_dir.empty() || o.duration_s <= 0) {
    std::fprintf(stderr, "gap-soak: --out, a source dir and a positive --duration-s are required\n");
    return 2;
  }
  std::error_code ec;
  fs::create_directories(o.out_dir + "/rec", ec);
  if (ec) {
    std::fprintf(stderr, "gap-soak: cannot create %s: %s\n", o.out_dir.c_str(), ec.message().c_str());
    return 2;
  }
  const std::string bin = o.bin_dir.empty() ? fs::canonical("/proc/self/exe").parent_path().string() : o.bin_dir;
  const std::string url = !o.lcm_url.empty() ? o.lcm_url
                                             : "udpm://239.255.76.67:" + std::to_string(20000 + getpid() % 30000) +
                                                   "?ttl=0&recv_buf_size=8388608";
  const std::string launch_path = o.out_dir + "/soak-launch.toml";
  {
    std::ofstream f(launch_path);
    f << launch_file_text(o, url, o.out_dir + "/rec");
  }
  const gap::RobotModel robot = gap::RobotModel::load(o.source_dir + "/robots/gap6/robot.toml");
  // The rest check needs the servo's own chunk timing (config/servo.toml, as the stack runs it).
  RestParams rest = o.rest;
  {
    gap::controller::ServoConfig servo;
    gap::ConfigSchema schema;
    servo.bind(schema);
    schema.load(o.source_dir + "/config/servo.toml");
    rest.expiry_margin_s = servo.expiry_margin_ms * 1e-3;
    rest.source_timeout_s = servo.source_timeout_ms * 1e-3;
  }
  Monitor monitor(url, robot, rest);
  monitor.start();
  const std::vector<Fault> schedule = soak_schedule(o);

  // gap-launch, its output through a pipe into launch.log and the watcher.
  const std::string marker = "GAP_SOAK_RUN=" + std::to_string(getpid()) + "-" + std::to_string(gap::wall_us());
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error("gap-soak: pipe failed");
  gap::ChildSpec spec;
  spec.argv = {bin + "/gap-launch", launch_path};
  for (char** e = environ; *e != nullptr; ++e) spec.env.emplace_back(*e);
  spec.env.push_back(marker);
  spec.own_group = true;
  spec.output_fd = fds[1];
  spec.stdin_null = true;
  spec.death_signal = SIGKILL;  // gap-soak killed: gap-launch (and through it the stack) goes too
  const double t0 = now_s();
  auto launch = std::make_unique<gap::ChildProcess>(spec);
  close(fds[1]);
  LaunchWatch watch;
  std::thread reader([fd = fds[0], &watch, path = o.out_dir + "/launch.log"] {
    std::ofstream log(path);
    std::string pending;
    char buf[4096];
    for (;;) {
      const ssize_t n = read(fd, buf, sizeof buf);
      if (n <= 0) break;
      pending.append(buf, static_cast<size_t>(n));
      size_t nl;
      while ((nl = pending.find('\n')) != std::string::npos) {
        const std::string l = pending.substr(0, nl);
        pending.erase(0, nl + 1);
        log << l << '\n';
        watch.line(l);
      }
      log.flush();
    }
    close(fd);
  });
  std::printf("gap-soak: stack on %s, seed %llu, %.0f s, out %s\n", url.c_str(), static_cast<unsigned long long>(o.seed),
              o.duration_s, o.out_dir.c_str());
  std::fflush(stdout);

  std::map<std::string, uint64_t> faults_by_kind, faults_by_target;
  nlohmann::json executed = nlohmann::json::array();
  std::vector<RecorderLife> lives;
  std::vector<std::pair<int64_t, int64_t>> record_freezes;  // [wall us] SIGSTOP .. SIGCONT of gap-record
  auto record_life = [&]() -> RecorderLife& {
    const auto files = watch.record_files();
    while (lives.size() < files.size()) {
      lives.emplace_back();
      lives.back().file = files[lives.size() - 1];
    }
    if (lives.empty()) lives.push_back({});
    return lives.back();
  };
  double max_recovery_s = 0.0;
  auto healthy = [&](std::string* why) {
    if (launch->poll() >= 0) {
      *why = "gap-launch exited";
      return false;
    }
    for (const auto& p : kProcesses) {
      if (watch.pid(p) == 0) {
        *why = p + " not running";
        return false;
      }
    }
    const Monitor::Ages a = monitor.ages();
    if (a.state > 0.5) *why = "no ARM_STATE for " + std::to_string(a.state) + " s";
    else if (a.command > 0.5) *why = "no ARM_COMMAND for " + std::to_string(a.command) + " s";
    else if (a.chunk > 2.0) *why = "no POLICY_ACTION for " + std::to_string(a.chunk) + " s";
    else return true;
    return false;
  };
  auto wait_healthy = [&](double timeout_s, std::string* why) {
    const double until = now_s() + timeout_s;
    while (now_s() < until) {
      if (healthy(why)) return true;
      if (gap::stop_requested() || launch->poll() >= 0) return false;
      sleep_s(0.05);
    }
    return healthy(why);
  };

  std::string why;
  bool broken = false;
  if (!wait_healthy(120.0, &why)) {
    monitor.add_violation("no_start", {{"why", why}});
    broken = true;
  }
  const double end_faults = t0 + o.duration_s - o.quiet_tail_s;
  std::string last_fault = "start";
  for (size_t i = 0; i < schedule.size() && !broken && !gap::stop_requested(); ++i) {
    const Fault& f = schedule[i];
    monitor.set_quiet(true);
    sleep_s(std::min(f.gap_s, std::max(0.0, end_faults - now_s())));
    monitor.set_quiet(false);
    if (now_s() + std::max(1.0, f.duration_s) > end_faults) break;
    const double fault_start = now_s();
    std::string target_down;  // a command path source whose stop starts an at-rest check
    if (f.target == "expert" || f.target == "servo") target_down = f.target;
    const int pid = f.target.empty() ? 0 : watch.pid(f.target);
    if (!f.target.empty() && pid == 0) continue;  // (cannot happen on a healthy stack)
    const std::string what = describe(f);
    switch (f.kind) {
      case FaultKind::kKill:
      case FaultKind::kTerm: {
        const int starts = watch.starts(f.target);
        if (f.target == "record") (f.kind == FaultKind::kKill ? record_life().killed : record_life().termed) = true;
        if (!target_down.empty()) monitor.source_down(target_down, what, true);
        kill(pid, f.kind == FaultKind::kKill ? SIGKILL : SIGTERM);
        const double until = now_s() + o.recovery_timeout_s;
        while (watch.starts(f.target) == starts && now_s() < until && launch->poll() < 0) sleep_s(0.02);
        if (!target_down.empty()) monitor.source_up();
        break;
      }
      case FaultKind::kFreeze:
      {
        if (!target_down.empty()) monitor.source_down(target_down, what, false);
        const int64_t stopped_at = gap::wall_us();
        kill(-pid, SIGSTOP);  // its process group: gap-record with its lcm-logger
        sleep_s(f.duration_s);
        kill(-pid, SIGCONT);
        if (f.target == "record") {
          record_life().frozen = true;
          record_freezes.emplace_back(stopped_at, gap::wall_us());
        }
        if (!target_down.empty()) monitor.source_up();
        break;
      }
      case FaultKind::kFlood: {
        Rng rng(f.seed);
        Templates t = monitor.templates();
        const double period = 1.0 / std::max(1, f.rate_hz);
        const double start = now_s();
        for (uint64_t k = 0; now_s() - start < f.duration_s; ++k) {
          if (k % 100 == 0) t = monitor.templates();
          monitor.inject(make_garbage(rng, t));
          const double next = start + static_cast<double>(k + 1) * period;
          sleep_s(next - now_s());
        }
        break;
      }
      case FaultKind::kHog: {
        std::atomic<bool> spin{true};
        std::vector<std::thread> hogs;
        for (int h = 0; h < f.threads; ++h)
          hogs.emplace_back([&spin] {
            volatile uint64_t x = 0;
            while (spin.load(std::memory_order_relaxed)) x = x + 1;
          });
        sleep_s(f.duration_s);
        spin = false;
        for (auto& h : hogs) h.join();
        break;
      }
    }
    ++faults_by_kind[fault_kind_name(f.kind)];
    if (!f.target.empty()) ++faults_by_target[std::string(fault_kind_name(f.kind)) + " " + f.target];
    if (!wait_healthy(o.recovery_timeout_s, &why)) {
      monitor.add_violation("no_recovery", {{"fault", what}, {"why", why}, {"timeout_s", o.recovery_timeout_s}});
      broken = true;
    }
    const double recovery = now_s() - fault_start - f.duration_s;
    max_recovery_s = std::max(max_recovery_s, recovery);
    executed.push_back({{"fault", what}, {"at_s", fault_start - t0}, {"recovered_after_s", recovery}});
    last_fault = what;
  }
  // The quiet tail: the stack runs on unharmed until the end.
  while (!broken && !gap::stop_requested() && now_s() < t0 + o.duration_s && launch->poll() < 0) sleep_s(0.1);
  if (!broken && !healthy(&why)) monitor.add_violation("unhealthy_at_end", {{"why", why}});
  for (const auto& p : watch.problems()) monitor.add_violation("launch", {{"line", p}});

  // Stop (or kill) gap-launch; nothing of the run may survive it.
  const double stop_start = now_s();
  if (launch->poll() < 0) kill(launch->pid(), o.kill_launch_at_end ? SIGKILL : SIGINT);
  const double stop_until = now_s() + 60.0;
  while (launch->poll() < 0 && now_s() < stop_until) sleep_s(0.05);
  if (launch->poll() < 0) {
    monitor.add_violation("launch_did_not_stop", {{"timeout_s", 60.0}});
    launch->stop(SIGKILL, 5.0);
  }
  const int launch_exit = launch->poll();
  const double stop_s = now_s() - stop_start;
  std::vector<std::pair<int, std::string>> left;
  const double orphan_until = now_s() + 10.0;
  while (!(left = marked_processes(marker)).empty() && now_s() < orphan_until) sleep_s(0.1);
  for (const auto& [p, name] : left) {
    monitor.add_violation("orphan", {{"pid", p}, {"comm", name}});
    kill(p, SIGKILL);
  }
  launch.reset();
  reader.join();
  monitor.stop();
  // Every file gap-record announced; SIGKILL to gap-launch kills gap-record too
  // (PR_SET_PDEATHSIG): then its last file may end cut.
  RecorderLife& last_life = record_life();
  if (o.kill_launch_at_end) last_life.killed = true;

  // The recordings: readable to the last complete event; every message of each channel's
  // seq runs present, except those lost while the recorder itself was frozen.
  nlohmann::json logs = nlohmann::json::array();
  std::map<std::string, uint64_t> recorded_by_channel, published_by_channel, missing_by_channel;
  for (const RecorderLife& life : lives) {
    if (life.file.empty()) continue;
    nlohmann::json lj{{"file", life.file}, {"recorder_frozen", life.frozen}, {"recorder_killed", life.killed},
                      {"recorder_terminated", life.termed}};
    try {
      gap::trainer::LogReader reader_log(life.file);
      std::map<std::string, SeqCounter> seqs;
      std::map<std::string, int64_t> last_ts;
      std::map<std::string, uint64_t> excused, unexcused;
      std::map<std::string, nlohmann::json> first_unexcused;
      std::map<std::string, uint64_t> injected_in_log;
      gap::trainer::LogEvent ev;
      while (reader_log.next(&ev)) {
        const std::string ch(ev.channel);
        if (monitor.injected(message_hash(ch, ev.data, ev.size))) {
          ++injected_in_log[ch];
          continue;
        }
        const int64_t seq = message_seq(ch, ev.data, ev.size);
        if (seq < 0) continue;
        const int64_t prev_seq = seqs[ch].last;
        const uint64_t lost = seqs[ch].add(seq);
        if (lost > 0) {
          const int64_t from = last_ts[ch], to = ev.timestamp;
          bool during_freeze = false;
          for (const auto& [a, b] : record_freezes) during_freeze = during_freeze || (from <= b + kThawGraceUs && to >= a);
          (during_freeze ? excused : unexcused)[ch] += lost;
          if (!during_freeze && first_unexcused.count(ch) == 0)
            first_unexcused[ch] = {{"after_seq", prev_seq}, {"next_seq", seq}, {"lost", lost}, {"log_timestamp_us", to}};
        }
        last_ts[ch] = ev.timestamp;
      }
      const auto& st = reader_log.stats();
      nlohmann::json chj = nlohmann::json::object();
      uint64_t missing = 0, missing_unexcused = 0;
      for (const auto& [ch, sc] : seqs) {
        chj[ch] = {{"recorded", sc.messages}, {"published_by_seq", sc.published()}, {"missing", sc.missing},
                   {"missing_while_recorder_frozen", excused[ch]}, {"seq_runs", sc.runs}};
        missing += sc.missing;
        missing_unexcused += unexcused[ch];
        recorded_by_channel[ch] += sc.messages;
        published_by_channel[ch] += sc.published() - excused[ch];
        missing_by_channel[ch] += unexcused[ch];
        if (unexcused[ch] > 0)
          monitor.add_violation("recorded_less_than_published",
                                {{"file", life.file}, {"channel", ch}, {"recorded", sc.messages},
                                 {"published_by_seq", sc.published()}, {"missing_outside_recorder_freezes", unexcused[ch]},
                                 {"first_gap", first_unexcused[ch]}});
      }
      lj["missing_outside_recorder_freezes"] = missing_unexcused;
      lj["events"] = st.events;
      lj["truncated_tail"] = st.truncated_tail;
      lj["corrupt_regions"] = st.corrupt_regions;
      lj["bytes_skipped"] = st.bytes_skipped;
      lj["missing"] = missing;
      lj["injected_recorded"] = injected_in_log;
      lj["channels"] = chj;
      // Corruption inside a log is never fine; a cut tail only after the recorder was killed.
      if (st.corrupt_regions > 0 || st.events == 0 || (st.truncated_tail && !life.killed))
        monitor.add_violation("log_unreadable", {{"file", life.file}, {"events", st.events}, {"corrupt_regions", st.corrupt_regions},
                                                 {"truncated_tail", st.truncated_tail}});
    } catch (const std::exception& e) {
      monitor.add_violation("log_unreadable", {{"file", life.file}, {"error", e.what()}});
    }
    logs.push_back(lj);
  }

  nlohmann::json report = monitor.report();
  report["seed"] = o.seed;
  report["duration_s"] = o.duration_s;
  report["wall_s"] = now_s() - t0;
  report["lcm_url"] = url;
  report["launch_file"] = launch_path;
  report["cameras"] = o.cameras;
  report["faults"] = {{"total", executed.size()}, {"by_kind", faults_by_kind}, {"by_target", faults_by_target},
                      {"schedule_length", schedule.size()}, {"executed", executed}};
  nlohmann::json restarts = nlohmann::json::object();
  for (const auto& p : kProcesses) restarts[p] = std::max(0, watch.starts(p) - 1);
  report["restarts"] = restarts;
  report["max_recovery_s"] = max_recovery_s;
  report["stop"] = {{"signal", o.kill_launch_at_end ? "SIGKILL" : "SIGINT"}, {"launch_exit_code", launch_exit}, {"seconds", stop_s},
                    {"orphans", left.size()}};
  report["recordings"] = logs;
  report["recorded_vs_published"] = {{"recorded", recorded_by_channel}, {"published_by_seq", published_by_channel},
                                     {"missing", missing_by_channel}};
  const auto la = gap::load_average();
  report["load_average_at_end"] = la;
  // The report last: re-read the violation count (log checks added some).
  nlohmann::json final_violations = monitor.report()["violations"];
  report["violations"] = final_violations;
  {
    std::ofstream f(o.out_dir + "/report.json");
    f << report.dump(2) << "\n";
  }
  const uint64_t nviol = final_violations["count"].get<uint64_t>();
  std::printf("gap-soak: %zu faults (", executed.size());
  bool first = true;
  for (const auto& [k, n] : faults_by_kind) {
    std::printf("%s%s %llu", first ? "" : ", ", k.c_str(), static_cast<unsigned long long>(n));
    first = false;
  }
  std::printf("), restarts sim %d servo %d expert %d record %d, %llu hostile messages, %llu commands checked, "
              "%zu recordings, %llu violations -> %s/report.json\n",
              watch.starts("sim") - 1, watch.starts("servo") - 1, watch.starts("expert") - 1, watch.starts("record") - 1,
              static_cast<unsigned long long>(report["injected"]["total"].get<uint64_t>()),
              static_cast<unsigned long long>(report["commands_checked"].get<uint64_t>()), logs.size(),
              static_cast<unsigned long long>(nviol), o.out_dir.c_str());
  for (const auto& d : final_violations["details"]) std::printf("  violation: %s\n", d.dump().c_str());
  std::fflush(stdout);
  return nviol == 0 ? 0 : 1;
}

}  // namespace gap::soak
