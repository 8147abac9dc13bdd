// gap-train's configuration: config/train.toml loads and equals the built-in defaults (which
// are gap-train-policy's TrainOptions), bad values are rejected (exit 2 from the process), flags
// override the file, and every policy option (PolicyOptions) round-trips through the file, --set
// and its flag, the same in `gap-train policy` and gap-train-policy.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "gap/common/config.hpp"
#include "gap/trainer_policy/config.hpp"
#include "run_process.hpp"
#include "train_config.hpp"

using gap::trainer::app::TrainConfig;
using gap::trainer_policy::PolicyOptions;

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
  c.policy_options->finish();
  return s.to_toml();
}

/// A command line parsed as one of the two programs parses it: `gap-train policy ARGS`
/// (subcommand = true) or `gap-train-policy ARGS`.
struct Parsed {
  TrainConfig cfg;
  gap::ConfigSchema schema;
  gap::trainer::app::ConfigArgs ca;
  CLI::App app{"test"};
  Parsed(bool subcommand, std::vector<std::string> args) {
    gap::trainer::app::add_config_options(app, ca);
    cfg.bind(schema);
    CLI::App* target = &app;
    if (subcommand) {
      target = app.add_subcommand("policy");
      target->fallthrough();
      args.insert(args.begin(), "policy");
    }
    cfg.policy_options->add_flags(*target);
    args.insert(args.begin(), "prog");
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    app.parse(static_cast<int>(argv.size()), argv.data());
    gap::trainer::app::load_then_flags(app, static_cast<int>(argv.size()), argv.data(), schema, ca, cfg);
  }
  const PolicyOptions::Option& option(const std::string& flag) const {
    for (const auto& o : cfg.policy_options->options())
      if (o.flag == flag) return o;
    throw std::runtime_error("no option " + flag);
  }
  std::string value(const std::string& flag) const { return option(flag).text(); }
};

/// A valid value other than the default, as the flag's argument.
std::string other_value(const PolicyOptions::Option& o) {
  using Kind = PolicyOptions::Option::Kind;
  switch (o.kind) {
    case Kind::kInt: {
      if (o.max > 1e9) return o.default_text == "12345" ? "54321" : "12345";  // seed
      const auto max = static_cast<int64_t>(o.max);
      return std::to_string(o.default_text == std::to_string(max) ? static_cast<int64_t>(o.min) : max);
    }
    case Kind::kDouble: {
      const double mid = (o.min + o.max) / 2;
      return gap::trainer_policy::shortest_text(gap::trainer_policy::shortest_text(mid) == o.default_text ? o.max : mid);
    }
    case Kind::kString:
      for (const auto& c : o.choices)
        if (c != o.default_text) return c;
      return o.default_text + "-other";
    case Kind::kSwitch: return "1";
  }
  return "";
}

std::string toml_literal(const PolicyOptions::Option& o, const std::string& v) {
  return o.kind == PolicyOptions::Option::Kind::kString ? "\"" + v + "\"" : v;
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
  // The [policy] defaults are gap-train-policy's: TrainConfig::policy is its TrainOptions,
  // loading the shipped file changes nothing in it.
  c.policy_options->finish();
  const gap::trainer_policy::TrainOptions o;
  CHECK(c.policy.epochs == o.epochs);
  CHECK(c.policy.batch == o.batch);
  CHECK(c.policy.lr == o.lr);
  CHECK(c.policy.seed == o.seed);
  CHECK(c.policy.device == o.device);
  CHECK(c.policy.augment_shift == o.augment_shift);
  CHECK(c.policy.gap.lambda == o.gap.lambda);
  CHECK(c.policy.gap.active_fraction == o.gap.active_fraction);
  CHECK(c.policy.model.preset == o.model.preset);
  CHECK(c.policy.model.mask_prob == o.model.mask_prob);
  CHECK(c.policy.model.aux_weight == o.model.aux_weight);
  // The one default method and GAP formula.
  CHECK(o.model.method == gap::trainer_policy::Method::kGap);
  CHECK(c.policy.model.method == gap::trainer_policy::Method::kGap);
  CHECK(o.gap.formula == gap::trainer_policy::GapFormula::kLinear);
  CHECK(c.policy.gap.formula == gap::trainer_policy::GapFormula::kLinear);
}

TEST_CASE("bad train.toml values are configuration errors naming the key") {
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.cpd.penalty=-1"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.cpd.min_segment=0"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"phases.rho=\"gaussian\""}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"policy.method=\"resnet\""}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"policy.gap.fraction=1.5"}), gap::ConfigError);
  CHECK_THROWS_AS(load_toml(kShipped, {"policy.mask_prob=-1"}), gap::ConfigError);  // no "< 0: default" any more
  try {
    load_toml(kShipped, {"policy.image_size=4"});  // 0 or >= 8: checked after loading
    FAIL("no error");
  } catch (const gap::ConfigError& e) {
    CHECK(e.key() == "policy.image_size");
  }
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
  const std::string file = temp_file("policy.toml", "[policy]\nepochs = 7\nlr = 0.2\n[policy.gap]\nlambda = 0.25\n");
  for (const bool sub : {true, false}) {
    const Parsed p(sub, {"--config", file, "--epochs", "3", "--set=policy.lr=0.1", "--data", "D", "--lr=0.5",
                         "--print-config", "--set", "policy.batch=8", "--out", "O"});
    CHECK(p.ca.print_config);
    CHECK(p.cfg.policy.epochs == 3);           // the flag over the file
    CHECK(p.cfg.policy.lr == 0.5);             // the flag over --set over the file
    CHECK(p.cfg.policy.batch == 8);            // --set over the default
    CHECK(p.cfg.policy.gap.lambda == 0.25);    // the file over the default
    CHECK(p.cfg.policy.data == "D");
    const auto cmd = p.cfg.policy_options->command();
    auto count = [&](const std::string& flag) { return std::count(cmd.begin(), cmd.end(), flag); };
    CHECK(count("--epochs") == 1);
    CHECK(count("--lr") == 1);
    CHECK(count("--mask-prob") == 1);  // every configurable option is forwarded
    CHECK(count("--resume") == 0);     // command-line-only options when given
    CHECK(count("--data") == 1);
    const auto it = std::find(cmd.begin(), cmd.end(), "--gap-lambda");
    REQUIRE(it != cmd.end());
    CHECK(*(it + 1) == "0.25");
    CHECK(*(std::find(cmd.begin(), cmd.end(), "--epochs") + 1) == "3");
    CHECK(*(std::find(cmd.begin(), cmd.end(), "--lr") + 1) == "0.5");
    CHECK_THROWS_AS(Parsed(sub, {"--data", "D", "--out", "O", "--config"}), CLI::ParseError);
    CHECK_THROWS_AS(Parsed(sub, {"--data", "D", "--out", "O", "--gap-fraction", "1.5"}), CLI::ParseError);
    CHECK_THROWS_AS(Parsed(sub, {"--data", "D", "--out", "O", "--method", "resnet"}), CLI::ParseError);
    CHECK_THROWS_AS(Parsed(sub, {"--out", "O"}), CLI::ParseError);  // --data is required
    try {
      Parsed(sub, {"--data", "D", "--out", "O", "--set", "policy.gap.fraction=1.5"});
      FAIL("no error");
    } catch (const gap::ConfigError& e) {
      CHECK(e.key() == "policy.gap.fraction");
    }
  }
}

TEST_CASE("every policy option round-trips through the config file, --set and its flag") {
  const Parsed defaults(false, {"--data", "D", "--out", "O"});
  const auto& options = defaults.cfg.policy_options->options();
  REQUIRE(options.size() >= 25);
  int configurable = 0;
  for (const auto& o : options) {
    const std::string v = other_value(o);
    INFO(o.flag << " " << o.key << " = " << v << " (default " << o.default_text << ")");
    REQUIRE(v != o.default_text);
    if (o.flag != "--data" && o.flag != "--out") CHECK(defaults.value(o.flag) == o.default_text);
    std::vector<std::vector<std::string>> ways;
    std::vector<std::string> flag = {o.flag};
    if (o.kind != PolicyOptions::Option::Kind::kSwitch) flag.push_back(v);
    ways.push_back(flag);
    if (!o.key.empty()) {
      ++configurable;
      ways.push_back({"--config", temp_file("one.toml", o.key + " = " + toml_literal(o, v) + "\n")});
      ways.push_back({"--set", o.key + "=" + toml_literal(o, v)});
      ways.push_back({"--set", o.key + "=" + v});  // a bare word is a string
    }
    for (auto args : ways) {
      INFO(args[0]);
      if (o.flag != "--data") args.insert(args.end(), {"--data", "D"});
      if (o.flag != "--out") args.insert(args.end(), {"--out", "O"});
      for (const bool sub : {true, false}) {
        const Parsed p(sub, args);
        CHECK(p.value(o.flag) == v);
        for (const auto& other : options)  // nothing else moved
          if (other.flag != o.flag && other.flag != "--data" && other.flag != "--out")
            CHECK(p.value(other.flag) == other.default_text);
        // What gap-train forwards to gap-train-policy parses back to the same options.
        const auto cmd = p.cfg.policy_options->command();
        const Parsed back(false, cmd);
        CHECK(back.cfg.policy_options->command() == cmd);
        CHECK(back.value(o.flag) == v);
      }
    }
  }
  CHECK(configurable >= 20);
}

TEST_CASE("gap-train policy and gap-train-policy take the same options with the same defaults") {
  // Both programs parse through Parsed's two set-ups (gap_train.cpp, gap_train_policy.cpp).
  std::vector<std::string> all = {"--data", "D", "--out", "O"};
  const Parsed d1(true, all), d2(false, all);
  CHECK(d1.cfg.policy_options->command() == d2.cfg.policy_options->command());
  CHECK(gap::trainer::app::policy_print_config(d1.schema, d1.cfg) ==
        gap::trainer::app::policy_print_config(d2.schema, d2.cfg));
  for (const auto& o : d1.cfg.policy_options->options()) {
    if (o.flag == "--data" || o.flag == "--out") continue;
    all.push_back(o.flag);
    if (o.kind != PolicyOptions::Option::Kind::kSwitch) all.push_back(other_value(o));
  }
  const Parsed a1(true, all), a2(false, all);
  CHECK(a1.cfg.policy_options->command() == a2.cfg.policy_options->command());
  for (const auto& o : a1.cfg.policy_options->options())
    if (o.flag != "--data" && o.flag != "--out") CHECK(a1.value(o.flag) == other_value(o));
  // The defaults are TrainOptions{}'s: training from the binding's defaults is training
  // with TrainOptions{} (the one default per option, method gap).
  d1.cfg.policy_options->finish();
  gap::trainer_policy::TrainOptions expect;
  expect.data = "D";
  expect.out = "O";
  CHECK(d1.cfg.policy.model.method == expect.model.method);
  CHECK(d1.value("--method") == "gap");
  CHECK(d1.cfg.policy.seed == expect.seed);
  CHECK(d1.cfg.policy.progress == expect.progress);
  CHECK(d1.cfg.policy.gap.reduce == expect.gap.reduce);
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
  auto pol_flag = run("policy --data D --out O --gap-fraction 1.5");
  CHECK(pol_flag.code == 2);
  CHECK_THAT(pol_flag.output, Catch::Contains("--gap-fraction") && Catch::Contains("policy.gap.fraction"));
  // gap-train-policy itself: the same file, the same options, the same output.
  const std::string policy_bin = std::string(GAP_BINARY_DIR) + "/bin/gap-train-policy ";
  const std::string args = "--config " + kShipped + " --set policy.gap.lambda=0.2 --epochs 3 --data D --out O --print-config";
  auto direct = gap::testing::run_process(policy_bin + args);
  CHECK(direct.code == 0);
  CHECK(direct.output == run("policy " + args).output);
  CHECK_THAT(direct.output, Catch::Contains("lambda = 0.2") && Catch::Contains("--gap-lambda 0.2"));
  auto direct_bad = gap::testing::run_process(policy_bin + "--config " + kShipped + " --set policy.gap.fraction=1.5 --data D --out O");
  CHECK(direct_bad.code == 2);
  CHECK_THAT(direct_bad.output, Catch::Contains("policy.gap.fraction"));
  auto direct_flag = gap::testing::run_process(policy_bin + "--data D --out O --epochs 0");
  CHECK(direct_flag.code == 2);
  CHECK_THAT(direct_flag.output, Catch::Contains("--epochs"));
  // The same defaults, and every option (each with a value other than its default) taken by
  // both programs alike.
  auto def_train = run("policy --data D --out O --print-config");
  auto def_policy = gap::testing::run_process(policy_bin + "--data D --out O --print-config");
  CHECK(def_train.code == 0);
  CHECK(def_train.output == def_policy.output);
  const Parsed defaults(false, {"--data", "D", "--out", "O"});
  std::string all;
  std::vector<std::string> expect;
  for (const auto& o : defaults.cfg.policy_options->options()) {
    std::string arg = o.flag;
    if (o.kind != PolicyOptions::Option::Kind::kSwitch)
      arg += " " + (o.flag == "--data" ? std::string("D") : o.flag == "--out" ? std::string("O") : other_value(o));
    all += " " + arg;
    expect.push_back(" " + arg);
  }
  auto all_train = run("policy" + all + " --print-config");
  auto all_policy = gap::testing::run_process(policy_bin + all + " --print-config");
  CHECK(all_train.code == 0);
  CHECK(all_train.output == all_policy.output);
  for (const auto& e : expect) CHECK_THAT(all_policy.output, Catch::Contains(e));
}
#endif
