#pragma once
/// @file run_process.hpp
/// Run a command line through the shell, capturing its stdout and stderr and its exit code:
/// for the tests that check how a real process exits (config errors -> 2, ...).

#include <sys/wait.h>

#include <array>
#include <cstdio>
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

}  // namespace gap::testing
