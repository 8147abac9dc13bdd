// gap-bench train end to end at the smallest sizes: the C++ sides, the Python reference
// (stock modules, one batch and whole epochs through a DataLoader from the dataset on disk),
// the dense-kernel table and gap-bench's environment section all produce their numbers. Not
// a timing test: speeds are only required to be positive.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include <string>

#include "run_process.hpp"

using nlohmann::json;

TEST_CASE("gap-bench train: every side of kernels, epochs and dense reports, with the environment") {
  const std::string scratch = std::string(GAP_BINARY_DIR) + "/tests/bench-train-smoke";
  const auto r = gap::testing::run_process_split(
      "OMP_WAIT_POLICY=PASSIVE " + std::string(GAP_BINARY_DIR) +
          "/bin/gap-bench train --skip-paper --skip-demo --threads 1 --repeats 1 --steps-small 1 --warmup 0 "
          "--batch-small 8 --epochs 2 --epoch-demos-small 2 --epoch-length-small 24 --dense-iters 1 --scratch " +
          scratch,
      scratch);
  INFO(r.err);
  REQUIRE(r.code == 0);
  const json j = json::parse(r.out);
  REQUIRE(j.contains("environment"));
  CHECK(j["environment"]["cpu_s"].get<double>() > 0);
  CHECK(j["environment"].contains("load_too_high"));
  CHECK(j["environment"]["blas"].get<std::string>() != "");
  REQUIRE(j["kernels"].size() == 1);
  const json& k = j["kernels"][0];
  for (const char* side : {"cpp", "cpp_aten", "python"}) {
    INFO(side << ": " << k[side].dump());
    CHECK_FALSE(k[side].contains("error"));
    CHECK(k[side]["samples_per_s_best"].get<double>() > 0);
  }
  CHECK(k["same_param_count"].get<bool>());
  REQUIRE(j["epochs"].size() == 1);
  const json& e = j["epochs"][0];
  for (const char* side : {"cpp", "python"}) {
    INFO(side << ": " << e[side].dump());
    CHECK_FALSE(e[side].contains("error"));
    CHECK(e[side]["samples_per_s_best"].get<double>() > 0);
    CHECK(e[side]["samples_per_cpu_s_best"].get<double>() > 0);
  }
  // Both sides train on the same split: the same samples per epoch.
  // (a mean over the steady epochs: compared to rounding, the printed values can look equal)
  INFO("cpp " << e["cpp"]["samples_per_epoch"].dump() << ", python " << e["python"]["samples_per_epoch"].dump());
  CHECK(e["cpp"]["samples_per_epoch"].get<double>() == Approx(e["python"]["samples_per_epoch"].get<double>()).epsilon(1e-9));
  REQUIRE(j["dense"].size() == 1);
  CHECK(j["dense"][0]["shapes"].size() == 15);
}
