// ServoConfig: config/servo.toml is complete and valid, bad values name their key.
#include <catch2/catch.hpp>

#include "gap/common/config.hpp"
#include "gap/controller/servo_config.hpp"
#include "gap/controller/servo_core.hpp"
#include "servo_test_util.hpp"

using gap::controller::ServoConfig;

TEST_CASE("config/servo.toml loads and matches the built-in defaults", "[config]") {
  ServoConfig defaults, loaded;
  gap::ConfigSchema a, b;
  defaults.bind(a);
  loaded.bind(b);
  b.load(std::string(GAP_SOURCE_DIR) + "/config/servo.toml");
  loaded.robot = gap::resolve_path(b.base_dir(), loaded.robot);
  CHECK(a.to_toml().size() > 0);
  // Every value in the file equals the struct default (the file documents the defaults).
  CHECK(loaded.chunk_max_age_ms == defaults.chunk_max_age_ms);
  CHECK(loaded.smoothing_ms == defaults.smoothing_ms);
  CHECK(loaded.ik_position_gain == defaults.ik_position_gain);
  CHECK(loaded.ik_singular_threshold == defaults.ik_singular_threshold);
  CHECK(loaded.estop_mode == defaults.estop_mode);
  CHECK(loaded.command_mode == defaults.command_mode);
  CHECK(loaded.watchdog_ms == defaults.watchdog_ms);
  // The robot path in the file resolves to the shipped description.
  CHECK_NOTHROW(gap::RobotModel::load(loaded.robot));
  CHECK(loaded.estop() == gap::controller::EstopMode::kHold);
  CHECK(loaded.command() == gap::controller::CommandMode::kPosition);
}

TEST_CASE("bad configuration values raise ConfigError naming the key", "[config]") {
  auto expect_key = [](const std::string& override_text, const std::string& key) {
    ServoConfig c;
    gap::ConfigSchema s;
    c.bind(s);
    try {
      s.load("", {override_text});
      FAIL("no error for " << override_text);
    } catch (const gap::ConfigError& e) {
      CHECK(e.key() == key);
    }
  };
  expect_key("servo.estop.mode=\"explode\"", "servo.estop.mode");
  expect_key("servo.ik.damping=-1", "servo.ik.damping");
  expect_key("servo.watchdog_ms=0", "servo.watchdog_ms");
  expect_key("servo.command.kp=[]", "servo.command.kp");
  expect_key("servo.chunk.smoothing_ms=\"a lot\"", "servo.chunk.smoothing_ms");
  expect_key("servo.no_such_key=1", "servo.no_such_key");
}

TEST_CASE("a robot with too many joints is refused with a clear error", "[config]") {
  std::string urdf = "<robot name='long'><link name='l0'/>";
  for (int i = 1; i <= 9; ++i) {
    urdf += "<link name='l" + std::to_string(i) + "'/><joint name='j" + std::to_string(i) +
            "' type='revolute'><parent link='l" + std::to_string(i - 1) + "'/><child link='l" +
            std::to_string(i) + "'/><axis xyz='0 0 1'/><limit lower='-1' upper='1' velocity='1' effort='1'/></joint>";
  }
  urdf += "</robot>";
  bool refused = false;
  try {
    const auto model = gap::RobotModel::from_urdf_string(urdf, "l0", "l9");
    gap::controller::ServoCore core(model, gap::controller::testing::default_config());
  } catch (const std::exception& e) {
    refused = true;
    INFO(e.what());
  }
  CHECK(refused);
}
