// Running cells (runner.hpp): child processes, done.json, locks, the local scheduler.
#include "gap/study/runner.hpp"

#include "json_file.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/syscall.h>
#include <sys/file.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <ctime>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <sstream>
#include <thread>

#include "gap/common/app.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/config.hpp"
#include "gap/study/gather.hpp"

extern char** environ;

namespace gap::study {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

double seconds_since(int64_t t0_us) { return static_cast<double>(monotonic_us() - t0_us) * 1e-6; }

double cpu_of(const rusage& ru) {
  return static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
         static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) * 1e-6;
}

/// CPU time of the calling thread: the runner's own cost of a cell, even with -j N.
double thread_cpu_seconds() {
  rusage ru{};
  getrusage(RUSAGE_THREAD, &ru);
  return cpu_of(ru);
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "?";
  return buf;
}

/// Writes `text` to `path` so that readers see the old file or the whole new one: a
/// temporary next to it, fsync, rename (atomic on one file system, NFS included).
void write_atomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp." + std::to_string(getpid()) + "." +
                          std::to_string(std::hash<std::thread::id>{}(std::this_thread::get_id()));
  const int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      close(fd);
      throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
    }
    done += static_cast<size_t>(n);
  }
  fsync(fd);
  close(fd);
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + std::strerror(errno));
  const int dir = open(fs::path(path).parent_path().c_str(), O_RDONLY | O_DIRECTORY);
  if (dir >= 0) {
    fsync(dir);
    close(dir);
  }
}

/// The children's environment: ours, with OMP_WAIT_POLICY=PASSIVE unless set (libgomp's
/// spinning threads lose 3-4x when anything else runs on the cores, docs/DEVELOPING.md).
std::vector<std::string> child_environment() {
  std::vector<std::string> env;
  bool has_omp = false;
  for (char** e = environ; e != nullptr && *e != nullptr; ++e) {
    env.emplace_back(*e);
    has_omp = has_omp || env.back().rfind("OMP_WAIT_POLICY=", 0) == 0;
  }
  if (!has_omp) env.emplace_back("OMP_WAIT_POLICY=PASSIVE");
  return env;
}

struct ChildRun {
  int exit_code = -1;
  double wall_s = 0.0, cpu_s = 0.0;
  bool interrupted = false;
};

/// Waits up to `timeout_ms` for `pid` to end: poll() on its pidfd (woken the moment it
/// exits; Linux >= 5.3), else a 5 ms sleep.
void wait_a_while(int pidfd, int timeout_ms) {
  if (pidfd >= 0) {
    pollfd p{pidfd, POLLIN, 0};
    poll(&p, 1, timeout_ms);
  } else {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

/// Runs one command to its end with its output in `log`. Waits in slices of 200 ms, not
/// blocking, so that a stop request (SIGINT / SIGTERM to the runner) reaches the child.
ChildRun run_child(const Command& cmd, const std::string& log, const std::vector<std::string>& env) {
  ChildSpec spec;
  spec.argv = cmd.argv;
  spec.env = env;
  spec.output = log;
  spec.stdin_null = true;
  spec.death_signal = SIGKILL;  // a killed runner leaves nothing writing into a cell it will redo
  ChildRun r;
  const int64_t t0 = monotonic_us();
  const pid_t pid = spawn_child(spec);
#ifdef SYS_pidfd_open
  const int pidfd = static_cast<int>(syscall(SYS_pidfd_open, pid, 0));
#else
  const int pidfd = -1;
#endif
  bool signalled = false;
  for (;;) {
    int status = 0;
    rusage ru{};
    const pid_t got = wait4(pid, &status, WNOHANG, &ru);
    if (got == pid) {
      r.exit_code = exit_code(status);
      r.cpu_s = cpu_of(ru);  // the child and every descendant it waited for
      break;
    }
    if (got < 0 && errno != EINTR) throw std::runtime_error(std::string("wait4: ") + std::strerror(errno));
    if (stop_requested() && !signalled) {
      kill(pid, SIGTERM);
      signalled = true;
      r.interrupted = true;
    }
    wait_a_while(pidfd, 200);
  }
  if (pidfd >= 0) close(pidfd);
  r.wall_s = seconds_since(t0);
  return r;
}

std::string tail_of(const std::string& path, size_t lines) {
  std::ifstream in(path);
  std::deque<std::string> last;
  std::string line;
  while (std::getline(in, line)) {
    last.push_back(line);
    if (last.size() > lines) last.pop_front();
  }
  std::string out;
  for (const auto& l : last) out += "    " + l + "\n";
  return out;
}

/// An exclusive, non-blocking lock on out/.locks/<id>, released when destroyed (or when the
/// process dies: flock locks go with the descriptor).
class CellLock {
 public:
  CellLock(const std::string& out_dir, const std::string& id) {
    std::string name = id;
    for (char& c : name)
      if (c == '/') c = '+';
    fs::create_directories(out_dir + "/.locks");
    const std::string path = out_dir + "/.locks/" + name + ".lock";
    fd_ = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error("cannot open " + path + ": " + std::strerror(errno));
    held_ = flock(fd_, LOCK_EX | LOCK_NB) == 0;
  }
  ~CellLock() {
    if (fd_ >= 0) close(fd_);
  }
  CellLock(const CellLock&) = delete;
  CellLock& operator=(const CellLock&) = delete;
  bool held() const { return held_; }

 private:
  int fd_ = -1;
  bool held_ = false;
};

std::string done_path(const std::string& out_dir, const Cell& c) { return cell_dir(out_dir, c) + "/done.json"; }

}  // namespace

bool cell_done(const std::string& out_dir, const Cell& cell) {
  std::error_code ec;
  return fs::is_regular_file(done_path(out_dir, cell), ec);
}

std::string resolve_bin_dir(const Grid& grid, const std::string& override_dir) {
  if (!override_dir.empty()) return fs::absolute(override_dir).lexically_normal().string();
  if (!grid.bin_dir.empty()) {
    fs::path p(grid.bin_dir);
    if (p.is_relative()) p = fs::absolute(grid.source).parent_path() / p;
    return p.lexically_normal().string();
  }
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot find the running executable (/proc/self/exe); give --bin DIR");
  return self.parent_path().string();
}

void write_plan(const Grid& grid, const std::vector<Cell>& cells, const RunOptions& o) {
  fs::create_directories(o.out_dir);
  const fs::path copy = fs::path(o.out_dir) / "grid.toml";
  std::error_code ec;
  if (!fs::exists(copy, ec) || !fs::equivalent(copy, grid.source, ec)) {
    std::ifstream in(grid.source, std::ios::binary);
    std::stringstream text;
    text << in.rdbuf();
    write_atomically(copy.string(), text.str());
  }
  json plan;
  plan["name"] = grid.name;
  plan["grid"] = copy.string();
  plan["bin_dir"] = o.bin_dir;
  plan["cells"] = json::array();
  json stages = json::object();
  for (const auto& c : cells) {
    json deps = json::array();
    for (size_t d : c.deps) deps.push_back(d);
    plan["cells"].push_back({{"index", c.index},
                             {"id", c.id},
                             {"stage", stage_name(c.stage)},
                             {"deps", deps},
                             {"commands", cell_signature(cell_commands(grid, c, o.out_dir, o.bin_dir), o.out_dir, o.bin_dir)}});
    json& s = stages[stage_name(c.stage)];
    if (s.is_null()) s = {{"first", c.index}, {"count", 0}};
    s["count"] = s["count"].get<size_t>() + 1;
  }
  plan["stages"] = stages;
  write_atomically(o.out_dir + "/plan.json", plan.dump(2) + "\n");
}

CellOutcome run_cell(const Grid& grid, const std::vector<Cell>& cells, size_t index, const RunOptions& o) {
  const int64_t t0 = monotonic_us();
  const double cpu0 = thread_cpu_seconds();
  if (index >= cells.size())
    throw ConfigError("--index", "", std::to_string(index) + " is not a cell: the grid has " + std::to_string(cells.size()) + " (0.." +
                                         std::to_string(cells.size() - 1) + ")");
  const Cell& cell = cells[index];
  const std::string dir = cell_dir(o.out_dir, cell);
  const std::vector<Command> commands = cell_commands(grid, cell, o.out_dir, o.bin_dir);
  const auto signature = cell_signature(commands, o.out_dir, o.bin_dir);
  CellOutcome out;

  CellLock lock(o.out_dir, cell.id);
  if (!lock.held()) {
    out.message = cell.id + ": another runner holds its lock (" + o.out_dir + "/.locks); not run";
    return out;
  }
  if (cell_done(o.out_dir, cell)) {
    const json done = detail::read_json_file(done_path(o.out_dir, cell));
    if (done.value("signature", json()) != json(signature))
      throw ConfigError(done_path(o.out_dir, cell), "signature",
                        "this cell was finished with other commands than " + grid.source +
                            " gives now (the grid changed); remove " + dir + " to redo it, or use another --out");
    out.result = CellResult::kAlreadyDone;
    out.message = cell.id + ": finished already";
    return out;
  }
  for (size_t d : cell.deps)
    if (!cell_done(o.out_dir, cells[d])) {
      out.message = cell.id + ": needs " + cells[d].id + " finished first";
      return out;
    }
  std::error_code ec;
  if (fs::exists(dir, ec)) fs::remove_all(dir);  // a partial cell: killed or failed before done.json
  fs::create_directories(dir);

  const std::vector<std::string> env = child_environment();
  json cmds = json::array();
  double children_wall = 0, children_cpu = 0;
  const std::string started = utc_now();
  for (const auto& cmd : commands) {
    const std::string log = dir + "/" + cmd.name + ".log";
    const ChildRun r = run_child(cmd, log, env);
    children_wall += r.wall_s;
    children_cpu += r.cpu_s;
    cmds.push_back({{"name", cmd.name}, {"argv", cmd.argv}, {"exit_code", r.exit_code}, {"wall_s", r.wall_s},
                    {"cpu_s", r.cpu_s}, {"log", cmd.name + ".log"}});
    if (r.exit_code != 0 || r.interrupted) {
      out.message = cell.id + ": " + cmd.name + (r.interrupted ? " interrupted" : " failed") + " (exit " +
                    std::to_string(r.exit_code) + "); " + log + " ends:\n" + tail_of(log, 15);
      write_atomically(dir + "/failed.json", json({{"command", cmd.name}, {"exit_code", r.exit_code}, {"commands", cmds}}).dump(2) + "\n");
      out.wall_s = seconds_since(t0);
      return out;
    }
  }
  if (!fs::exists(dir + "/" + cell_product(cell), ec)) {
    out.message = cell.id + ": its commands succeeded but " + dir + "/" + cell_product(cell) + " is missing";
    out.wall_s = seconds_since(t0);
    return out;
  }
  json done = {{"id", cell.id},
               {"index", cell.index},
               {"stage", stage_name(cell.stage)},
               {"task", cell.task},
               {"method", cell.method},
               {"train_seed", cell.train_seed},
               {"setting", cell.setting},
               {"commands", cmds},
               {"signature", signature},
               {"children_wall_s", children_wall},
               {"children_cpu_s", children_cpu},
               {"started_utc", started},
               {"finished_utc", utc_now()},
               {"host", host_name()},
               {"bin_dir", o.bin_dir}};
  // The runner's own time: everything in this call outside the children (lock, cleaning,
  // spawning, polling latency, writing done.json). done.json itself is the last step, so
  // its measured cost is estimated by the first write and included.
  out.wall_s = seconds_since(t0);
  done["wall_s"] = out.wall_s;
  done["runner_overhead_s"] = out.wall_s - children_wall;
  done["runner_cpu_s"] = thread_cpu_seconds() - cpu0;
  write_atomically(done_path(o.out_dir, cell), done.dump(2) + "\n");
  out.result = CellResult::kRan;
  std::ostringstream msg;
  msg.precision(3);
  msg << cell.id << ": finished in " << out.wall_s << " s (children " << children_cpu << " CPU-s; runner "
      << (out.wall_s - children_wall) << " s)";
  out.message = msg.str();
  return out;
}

int run_study(const Grid& grid, const RunOptions& o) {
  const int64_t t0 = monotonic_us();
  const double cpu0 = process_cpu_seconds();
  const std::vector<Cell> cells = plan_cells(grid);
  write_plan(grid, cells, o);
  enum class State { kPending, kRunning, kDone, kFailed, kBlocked };
  std::vector<State> state(cells.size(), State::kPending);
  const std::vector<size_t> order = run_order(cells, o.order);
  size_t already = 0;
  for (const auto& c : cells)
    if (cell_done(o.out_dir, c)) {
      run_cell(grid, cells, c.index, o);  // checks done.json against the grid (throws if it changed)
      state[c.index] = State::kDone;
      ++already;
    }
  if (!o.quiet)
    std::cout << grid.name << ": " << cells.size() << " cells, " << already << " finished already, " << o.jobs
              << " at once; " << o.out_dir << "\n"
              << std::flush;
  std::mutex mu;
  std::condition_variable cv;
  std::vector<std::thread> threads;
  size_t running = 0, finished = already, ran = 0;
  double cells_wall = 0;
  bool failed = false;
  const double setup_s = seconds_since(t0);
  std::unique_lock<std::mutex> lk(mu);
  for (;;) {
    // Cells whose dependency failed will not run.
    for (const auto& c : cells)
      if (state[c.index] == State::kPending)
        for (size_t d : c.deps)
          if (state[d] == State::kFailed || state[d] == State::kBlocked) state[c.index] = State::kBlocked;
    const bool may_start = !stop_requested() && (!failed || o.keep_going);
    for (size_t i : order) {
      const Cell& c = cells[i];
      if (!may_start || running >= static_cast<size_t>(std::max(1, o.jobs))) break;
      if (state[c.index] != State::kPending) continue;
      bool ready = true;
      for (size_t d : c.deps) ready = ready && state[d] == State::kDone;
      if (!ready) continue;
      state[c.index] = State::kRunning;
      ++running;
      threads.emplace_back([&, index = c.index] {
        CellOutcome r;
        try {
          r = run_cell(grid, cells, index, o);
        } catch (const std::exception& e) {
          r.message = cells[index].id + ": " + e.what();
        }
        std::lock_guard<std::mutex> g(mu);
        const bool ok = r.result != CellResult::kFailed;
        state[index] = ok ? State::kDone : State::kFailed;
        failed = failed || !ok;
        ++finished;
        --running;
        ran += r.result == CellResult::kRan;
        cells_wall += r.wall_s;
        if (!o.quiet || !ok)
          (ok ? std::cout : std::cerr) << "[" << finished << "/" << cells.size() << "] " << r.message << "\n" << std::flush;
        cv.notify_all();
      });
    }
    if (running == 0) break;
    cv.wait_for(lk, std::chrono::milliseconds(200));  // also wakes to notice a stop request
  }
  lk.unlock();
  for (auto& t : threads) t.join();
  size_t done = 0, blocked = 0;
  for (State s : state) {
    done += s == State::kDone;
    blocked += s == State::kBlocked;
  }
  std::string gathered;
  const int64_t gather_t0 = monotonic_us();
  if (done == cells.size()) {
    const GatherSummary g = gather(o.out_dir);
    gathered = g.markdown + "\nwrote " + g.study_json + ", " + g.table_md + ", " + g.plot_png + "\n";
  }
  // One line per invocation: the runner's cost around the cells (planning, checking finished
  // cells, scheduling, gathering), next to the cells' own wall time.
  const double wall = seconds_since(t0);
  const json record = {{"finished_utc", utc_now()}, {"host", host_name()}, {"jobs", o.jobs}, {"cells", cells.size()},
                       {"cells_run", ran}, {"cells_done", done}, {"wall_s", wall}, {"cells_wall_s", cells_wall},
                       {"setup_s", setup_s}, {"gather_s", seconds_since(gather_t0)},
                       {"runner_process_cpu_s", process_cpu_seconds() - cpu0}};
  std::ofstream(o.out_dir + "/runs.jsonl", std::ios::app) << record.dump() << "\n";
  if (done == cells.size()) {
    if (!o.quiet) std::cout << gathered;
    return 0;
  }
  std::cerr << grid.name << (stop_requested() ? ": stopped by a signal; " : ": ") << done << " of " << cells.size() << " cells finished"
            << (blocked ? ", " + std::to_string(blocked) + " not run (a dependency failed)" : std::string()) << "; run again to continue\n";
  return 1;
}

}  // namespace gap::study
