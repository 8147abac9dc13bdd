// gap-train's configuration: config/train.toml loads and equals the built-in defaults (which
// equal gap-train-policy's), bad values are rejected (exit 2 from the process), flags override
// the file, and the [policy] section becomes gap-train-policy's flags.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "gap/common/config.hpp"
#include "gap/trainer_policy/config.hpp"
#include "run_process.hpp"
#include "train_config.hpp"

using gap::trainer::app::TrainConfig;

namespace {

const std::string kShipped = std::string(GAP_SOURCE_DIR) + "/config/train.toml";

std::string temp_file(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() / ("gap_train_cfg_" + std::to_string(getpid()) + "_" + name);
  std::ofstream(path) << text;
  return path.string();
}

std::string load_toml(const std::string& file, const std::vector<std::string>& sets = {}) {
  TrainConfig c;
  gap::ConfigSchema s;
  c.bind(s);
  s.load(file, sets);
  return s.to_toml();
}

}  // namespace

TEST_CASE("config/train.toml loads and holds the built-in defaults") {
  TrainConfig c;
  gap::ConfigSchema s;
  c.bind(s);
  const std::string defaults = s.to_toml();
  REQUIRE_NOTHROW(s.load(kShipped));
  CHECK(s.to_toml() == defaults);
  CHECK(c.phases.penalty == gap::trainer::CpdParams{}.penalty);
  CHECK(c.phases.min_segment == gap::trainer::CpdParams{}.min_segment);
  CHECK(c.phases.lstm.steps == gap::trainer::LstmTrainOptions{}.steps);
  // The [policy] defaults are gap-train-policy's (its option structs' defaults).
  const gap::trainer_policy::TrainOptions o;
  CHECK(c.policy.epochs == o.epochs);
  CHECK(c.policy.batch == o.batch);
  CHECK(c.policy.lr == o.lr);
  CHECK(c.policy.weight_decay == o.weight_decay);
  CHECK(c.policy.seed == static_cast<int64_t>(o.seed));
  CHECK(c.policy.device == o.device);
  CHECK(c.policy.threads == o.threads);
  CHECK(c.policy.loader_threads == o.loader_threads);
  CHECK(c.policy.augment_shift == o.augment_shift);
  CHECK(c.policy.max_steps_per_epoch == o.max_steps_per_epoch);
  CHECK(c.policy.gap_lambda == o.gap.lambda);
  CHECK(c.policy.gap_fraction == o.gap.active_fraction);
  CHECK(c.policy.preset == o.model.preset);
  CHECK(o.gap.formula == gap::trainer_policy::GapFormula::kLinear);
  CHECK(c.policy.gap_formula == "linear");
}

TEST_CASE("bad train.toml values are configuration errors naming the key") {
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.cpd.penalty=-1"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.cpd.min_segment=0"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.rho=\"gaussian\""}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"policy.method=\"resnet\""}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"policy.gap.fraction=1.5"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(temp_file("unknown.toml", "[phases.cpd]\npenalti = 1\n")), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(temp_file("type.toml", "[policy]\nepochs = \"many\"\n")), gap::ConfigError);
  try {
    load_toml(kShipped, {"phases.lstm.hidden=0"});
    FAIL("no error");
  } catch (const gap::ConfigError& e) {
    CHECK(e.key() == "phases.lstm.hidden");
  }
  CHECK_THAT(load_toml(kShipped, {"phases.cpd.penalty=2.5"}), Catch::Contains("penalty = 2.5"));
}

TEST_CASE("gap-train policy: config flags first, the command line's own flags win") {
  using gap::trainer::app::policy_command;
  using gap::trainer::app::split_config_args;
  const auto ca = split_config_args({"--config", "f.toml", "--epochs", "3", "--set=policy.lr=0.1", "--data", "D",
                                     "--lr=0.5", "--print-config", "--set", "policy.batch=8"});
  CHECK(ca.file == "f.toml");
  CHECK(ca.overrides == std::vector<std::string>{"policy.lr=0.1", "policy.batch=8"});
  CHECK(ca.print_config);
  CHECK(ca.rest == std::vector<std::string>{"--epochs", "3", "--data", "D", "--lr=0.5"});
  CHECK_THROWS_AS(split_config_args({"--data", "D", "--config"}), gap::ConfigError);
  CHECK_THROWS_AS(split_config_args({"--config="}), gap::ConfigError);
  gap::trainer::app::PolicyConfig pc;
  pc.epochs = 7;
  pc.gap_lambda = 0.25;
  const auto cmd = policy_command(pc, true, ca.rest);
  auto count = [&](const std::string& flag) { return std::count(cmd.begin(), cmd.end(), flag); };
  CHECK(count("--epochs") == 1);  // the user's
  CHECK(count("--lr") == 0);      // given as --lr=0.5
  CHECK(count("--lr=0.5") == 1);
  CHECK(count("--batch") == 1);
  CHECK(count("--mask-prob") == 0);  // < 0: left to the method's default
  const auto it = std::find(cmd.begin(), cmd.end(), "--gap-lambda");
  REQUIRE(it != cmd.end());
  CHECK(*(it + 1) == "0.25");
  CHECK(std::find(cmd.begin(), cmd.end(), "--epochs") + 1 == std::find(cmd.begin(), cmd.end(), "3"));
  // Without a configuration the arguments pass through unchanged.
  CHECK(policy_command(pc, false, ca.rest) == ca.rest);
}

#ifdef GAP_HAVE_GAP_TRAIN
namespace {
gap::testing::ProcessResult run(const std::string& args) {
  return gap::testing::run_process(std::string(GAP_BINARY_DIR) + "/bin/gap-train " + args);
}
}  // namespace

TEST_CASE("gap-train --config: the shipped file loads, flags override it, bad values exit 2", "[process]") {
  auto ok = run("phases --data /nonexistent --config " + kShipped + " --print-config");
  CHECK(ok.code == 0);
  CHECK_THAT(ok.output, Catch::Contains("[phases.cpd]") && Catch::Contains("penalty = 1"));
  auto flag = run("--config " + kShipped + " phases --data /nonexistent --penalty 2 --set phases.cpd.penalty=3 --print-config");
  CHECK(flag.code == 0);
  CHECK_THAT(flag.output, Catch::Contains("penalty = 2"));
  auto set = run("phases --data /nonexistent --config " + kShipped + " --set phases.cpd.min_segment=9 --print-config");
  CHECK_THAT(set.output, Catch::Contains("min_segment = 9"));
  auto range = run("phases --data /nonexistent --config " + kShipped + " --set phases.cpd.penalty=-1");
  CHECK(range.code == 2);
  CHECK_THAT(range.output, Catch::Contains("phases.cpd.penalty"));
  auto bad = run("dataset --logs x --out y --config " + temp_file("bad.toml", "[dataset]\nwidth = 4\n"));
  CHECK(bad.code == 2);
  CHECK_THAT(bad.output, Catch::Contains("dataset.width"));
  auto missing = run("phases --data x --config /no/such/train.toml");
  CHECK(missing.code == 2);
  // policy: checked by gap-train before gap-train-policy runs.
  auto pol = run("policy --config " + kShipped + " --epochs 3 --data D --out O --print-config");
  CHECK(pol.code == 0);
  CHECK_THAT(pol.output, Catch::Contains("# gap-train-policy --method gap") && Catch::Contains("--epochs 3") &&
                             !Catch::Contains("--epochs 100"));
  auto pol_bad = run("policy --config " + kShipped + " --set policy.fusion=\\\"stack\\\" --data D --out O");
  CHECK(pol_bad.code == 2);
  CHECK_THAT(pol_bad.output, Catch::Contains("policy.fusion"));
}
#endif
