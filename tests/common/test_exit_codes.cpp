// Configuration errors stop a process with exit code 2 and a message naming the key.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "run_process.hpp"

namespace {
gap::testing::ProcessResult run(const std::string& args) {
  return gap::testing::run_process(std::string(GAP_BINARY_DIR) + "/tests/gap-test-config-app " + args);
}
std::string temp_file(const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() / ("gap_exit_" + std::to_string(getpid()) + ".toml");
  std::ofstream(path) << text;
  return path.string();
}
}  // namespace

TEST_CASE("configuration errors exit 2 naming the key", "[config][process]") {
  CHECK(run("").code == 0);
  auto ok = run("--set app.rate_hz=50");
  CHECK(ok.code == 0);
  CHECK_THAT(ok.output, Catch::Contains("rate=50"));

  auto unknown = run("--config " + temp_file("[app]\nrat_hz = 5\n"));
  CHECK(unknown.code == 2);
  CHECK_THAT(unknown.output, Catch::Contains("app.rat_hz"));

  auto type = run("--config " + temp_file("[app]\nrate_hz = \"x\"\n"));
  CHECK(type.code == 2);
  CHECK_THAT(type.output, Catch::Contains("app.rate_hz") && Catch::Contains("wrong type"));

  auto range = run("--set app.rate_hz=5000");
  CHECK(range.code == 2);
  CHECK_THAT(range.output, Catch::Contains("app.rate_hz") && Catch::Contains("[1, 1000]"));

  auto missing = run("--config /no/such/file.toml");
  CHECK(missing.code == 2);
  CHECK_THAT(missing.output, Catch::Contains("/no/such/file.toml"));

  auto cli = run("--no-such-flag");
  CHECK(cli.code == 2);

  auto help = run("--help");
  CHECK(help.code == 0);
  CHECK_THAT(help.output, Catch::Contains("--config") && Catch::Contains("--set") && Catch::Contains("--lcm-url"));

  auto dump = run("--set app.rate_hz=7 --print-config");
  CHECK(dump.code == 0);
  CHECK_THAT(dump.output, Catch::Contains("[app]") && Catch::Contains("rate_hz = 7"));
}
