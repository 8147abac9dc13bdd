// gap-teleop as a process: --help, --print-config, configuration errors exit 2 before
// anything starts, a keyboard without a terminal exits 1.
#include <catch2/catch.hpp>

#include <cstdlib>
#include <string>

#include "run_process.hpp"

namespace {
const std::string kTeleop = std::string(GAP_BINARY_DIR) + "/bin/gap-teleop";
const std::string kConfig = std::string(" --config ") + GAP_SOURCE_DIR + "/config/teleop.toml";
}  // namespace

TEST_CASE("gap-teleop --help and --print-config") {
  auto r = gap::testing::run_process(kTeleop + " --help");
  CHECK(r.code == 0);
  CHECK(r.output.find("teleop.deadman_timeout_s") != std::string::npos);
  CHECK(r.output.find("w/s +x/-x") != std::string::npos);
  r = gap::testing::run_process(kTeleop + kConfig + " --print-config");
  CHECK(r.code == 0);
  CHECK(r.output.find("deadman = \"BTN_TL\"") != std::string::npos);
}

TEST_CASE("gap-teleop configuration errors exit 2") {
  const char* bad[] = {
      " --set teleop.rate_hz=500",                       // out of range
      " --set teleop.bogus=1",                           // unknown key
      " --set teleop.input=\\\"joystick\\\"",            // not a choice
      " --set teleop.axis_scale=[1,1]",                  // wrong size
      " --input evdev",                                  // no device
      " --input evdev --device /dev/null --set teleop.evdev.axis.vx=\\\"ABS_NOPE\\\"",   // unknown code
      " --input evdev --device /dev/null --set teleop.evdev.button.deadman=\\\"ABS_X\\\"",  // an axis as a button
  };
  for (const char* args : bad) {
    INFO(args);
    const auto r = gap::testing::run_process(kTeleop + kConfig + args + " --lcm-url memq://");
    CHECK(r.code == 2);
    CHECK(r.output.find("configuration error") != std::string::npos);
  }
  auto r = gap::testing::run_process(kTeleop + " --config /nonexistent/teleop.toml");
  CHECK(r.code == 2);
  const std::string script = std::string(GAP_BINARY_DIR) + "/tests/bad_teleop_script.txt";
  std::system(("printf '0.1 BTN_TL 1\\n0.2 ABS_WHAT 3\\n' > " + script).c_str());
  r = gap::testing::run_process(kTeleop + kConfig + " --input evdev --device " + script + " --lcm-url memq://");
  CHECK(r.code == 2);
  CHECK(r.output.find("line 2") != std::string::npos);
}

TEST_CASE("gap-teleop with the keyboard and no terminal exits 1 with a reason") {
  // setsid: no controlling terminal, so /dev/tty cannot be opened either.
  const auto r = gap::testing::run_process("setsid -w " + kTeleop + kConfig + " --lcm-url memq:// < /dev/null");
  CHECK(r.code == 1);
  CHECK(r.output.find("needs a terminal") != std::string::npos);
}
