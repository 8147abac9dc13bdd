// The Java type jar holds every LCM type, and tools/lcm-spy starts with it under xvfb-run.
#include <catch2/catch.hpp>

#include <filesystem>

#include "child_process.hpp"

namespace fs = std::filesystem;

namespace {
std::vector<std::string> type_names() {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(std::string(GAP_SOURCE_DIR) + "/lcmtypes"))
    if (e.path().extension() == ".lcm") names.push_back(e.path().stem().string());
  return names;
}
}  // namespace

TEST_CASE("the type jar contains every type", "[lcm-spy]") {
  const std::string jar = std::string(GAP_BINARY_DIR) + "/lcmtypes/gap_lcmtypes.jar";
  REQUIRE(fs::exists(jar));
  gap::tools::testing::ChildProcess list({"jar", "tf", jar});
  REQUIRE(list.wait_exit(60) != -1);
  const std::string out = list.output();
  const auto names = type_names();
  REQUIRE(names.size() >= 13);
  for (const auto& n : names) {
    INFO(n);
    CHECK_THAT(out, Catch::Contains("gap/" + n + ".class"));
  }
}

TEST_CASE("tools/lcm-spy starts under xvfb-run, finds our types and stays up", "[lcm-spy][process]") {
  gap::tools::testing::ChildProcess spy({"xvfb-run", "-a", std::string(GAP_SOURCE_DIR) + "/tools/lcm-spy",
                               "--lcm-url=" + gap::tools::testing::unique_udpm_url(3)},
                              {"GAP_BUILD_DIR=" + std::string(GAP_BINARY_DIR)});
  const std::string expected = "Found " + std::to_string(type_names().size()) + " LCM types";
  REQUIRE(spy.wait_for(expected, 60));
  // It stays up: no exit within a few seconds (judged by process state, not timing).
  std::this_thread::sleep_for(std::chrono::seconds(3));
  CHECK(spy.running());
  CHECK_THAT(spy.output(), !Catch::Contains("Exception"));
}
