#pragma once
/// @file run_process.hpp
/// Run a command line through the shell, capturing its stdout and stderr and its exit code:
/// for the tests that check how a real process exits (config errors -> 2, ...).

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

namespace gap::testing {

struct ProcessResult {
  int code = -1;        ///< exit code; -1 if it could not start or did not exit normally
  std::string output;   ///< stdout and stderr together
};

/// `command` runs under /bin/sh with stderr joined to stdout.
inline ProcessResult run_process(const std::string& command) {
  ProcessResult r;
  FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  std::array<char, 512> buf{};
  while (std::fgets(buf.data(), static_cast<int>(buf.size()), p) != nullptr) r.output += buf.data();
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// The whole file as bytes ("" if it cannot be read).
inline std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

struct SplitResult {
  int code = -1;          ///< exit code; -1 if it did not exit normally
  bool signaled = false;  ///< killed by a signal (a shell reports a child's as exit 128 + n)
  std::string out, err;   ///< stdout and stderr, apart
};

/// `command` runs under /bin/sh; stdout and stderr go through files `scratch`.out / .err.
inline SplitResult run_process_split(const std::string& command, const std::string& scratch) {
  const std::string out = scratch + ".out", err = scratch + ".err";
  const int st = std::system((command + " > " + out + " 2> " + err).c_str());
  SplitResult r;
  r.signaled = WIFSIGNALED(st) || (WIFEXITED(st) && WEXITSTATUS(st) >= 128);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

}  // namespace gap::testing
