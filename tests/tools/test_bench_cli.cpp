// gap-bench's command line: every registered benchmark (GAP_BENCHES, from gap_add_bench)
// prints its help and exits 0 for --help without running, and exits 2 with a message for a
// flag it does not know; the dispatcher itself lists them all and exits 2 on no or an
// unknown name.
#include <catch2/catch.hpp>

#include <sstream>
#include <string>
#include <vector>

#include "run_process.hpp"

namespace {

const std::string kBench = std::string(GAP_BINARY_DIR) + "/bin/gap-bench";

std::vector<std::string> registered_benches() {
  std::vector<std::string> names;
  std::stringstream ss(GAP_BENCHES);
  for (std::string n; std::getline(ss, n, ',');)
    if (!n.empty()) names.push_back(n);
  return names;
}

}  // namespace

TEST_CASE("gap-bench NAME --help prints the benchmark's usage and exits 0 without running it", "[bench][process]") {
  const auto names = registered_benches();
  REQUIRE_FALSE(names.empty());
  for (const auto& name : names) {
    const auto r = gap::testing::run_process(kBench + " " + name + " --help");
    INFO(name << ": " << r.output);
    CHECK(r.code == 0);
    CHECK_THAT(r.output, Catch::Contains("Usage: gap-bench " + name));
    CHECK_THAT(r.output, !Catch::Contains("\"environment\""));  // the benchmark did not run
  }
}

TEST_CASE("gap-bench NAME with an unknown flag exits 2 and says which", "[bench][process]") {
  for (const auto& name : registered_benches()) {
    const auto r = gap::testing::run_process(kBench + " " + name + " --bogus-flag");
    INFO(name << ": " << r.output);
    CHECK(r.code == 2);
    CHECK_THAT(r.output, Catch::Contains("--bogus-flag"));
    CHECK_THAT(r.output, Catch::Contains("--help"));
  }
}

TEST_CASE("gap-bench lists the benchmarks, and exits 2 on no name or an unknown one", "[bench][process]") {
  const auto none = gap::testing::run_process(kBench);
  CHECK(none.code == 2);
  for (const auto& name : registered_benches()) CHECK_THAT(none.output, Catch::Contains(" " + name));
  const auto help = gap::testing::run_process(kBench + " --help");
  CHECK(help.code == 0);
  CHECK_THAT(help.output, Catch::Contains("usage: gap-bench NAME"));
  const auto unknown = gap::testing::run_process(kBench + " no-such-bench");
  CHECK(unknown.code == 2);
  CHECK_THAT(unknown.output, Catch::Contains("no benchmark 'no-such-bench'"));
}
