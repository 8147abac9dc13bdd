// gap::spawn_child / ChildProcess: exit codes, output files, stopping a tree, exec failures.
#include <catch2/catch.hpp>

#include <signal.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "gap/common/child_process.hpp"

using gap::ChildProcess;
using gap::ChildSpec;

namespace {
std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}
}  // namespace

TEST_CASE("child_process: exit codes, output to a file, the environment, exec failure") {
  const auto dir = std::filesystem::temp_directory_path() / ("gap-test-child-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  {
    ChildProcess c({{"sh", "-c", "echo out; echo err >&2; exit 3"}, {}, false, 0, (dir / "o.txt").string(), -1, false});
    CHECK(c.wait() == 3);
    CHECK(slurp((dir / "o.txt").string()) == "out\nerr\n");
  }
  {
    ChildSpec s{{"sh", "-c", "echo $GAP_TEST_VAR"}, {"GAP_TEST_VAR=42", "PATH=/usr/bin:/bin"}, false, 0,
                (dir / "e.txt").string(), -1, false};
    ChildProcess c(s);
    CHECK(c.wait() == 0);
    CHECK(slurp((dir / "e.txt").string()) == "42\n");
  }
  {
    ChildProcess c({{"gap-no-such-program-xyz"}, {}, false, 0, (dir / "x.txt").string(), -1, false});
    CHECK(c.wait() == 127);
    CHECK(slurp((dir / "x.txt").string()).find("gap-no-such-program-xyz: cannot execute") != std::string::npos);
  }
  CHECK_THROWS(ChildProcess(ChildSpec{}));
  std::filesystem::remove_all(dir);
}

TEST_CASE("child_process: stop() sends the signal, then SIGKILLs the whole group after the grace period") {
  {
    ChildSpec s;
    s.argv = {"sleep", "30"};
    ChildProcess c(s);
    CHECK(c.poll() == -1);
    CHECK(c.stop(SIGINT, 5.0) == 128 + SIGINT);
    CHECK(WIFSIGNALED(c.wait_status()));
  }
  // A child that ignores SIGINT and has a grandchild: both die with the group's SIGKILL.
  const auto t0 = std::chrono::steady_clock::now();
  ChildSpec s;
  s.argv = {"sh", "-c", "trap '' INT; sleep 30 & wait"};
  s.own_group = true;
  ChildProcess c(s);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let sh start its sleep
  CHECK(c.stop(SIGINT, 0.3) == 128 + SIGKILL);
  CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(10));
  // No process left in its group (the grandchild, a zombie until init reaps it, may take a moment).
  bool gone = false;
  for (int i = 0; i < 500 && !gone; ++i) {
    gone = kill(-c.pid(), 0) != 0;
    if (!gone) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  CHECK(gone);
}
