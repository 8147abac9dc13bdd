// gap-driver-serial against the Dynamixel bus emulator over a real pty: safe start, goal
// writes, retries and counters, hardware errors and reboot, current control, gripper.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>

#include "driver_fixtures.hpp"
#include "run_process.hpp"

using namespace gap;
using namespace gap::drivers;
using drivers::testing::command_for;
using drivers::testing::SerialRig;

namespace {
bool has(const arm_state_t& s, int32_t bit) { return (s.fault_flags & bit) != 0; }
namespace x = dxl::xseries;
}  // namespace

TEST_CASE("serial: safe start reads with torque off, goal = present, then torque on", "[serial]") {
  const std::vector<double> start = {0.4, -0.5, 1.0, -1.5, 0.3, 2.0};
  SerialRig rig(start);
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kEnabling);
  CHECK_FALSE(rig.emu->view(1).torque);
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int i = 0; i < 6; ++i) {
    const auto v = rig.emu->view(static_cast<uint8_t>(i + 1));
    CHECK(v.torque);
    CHECK(v.mode == x::kModePosition);
    CHECK(v.max_goal_jump_on_enable <= 1);  // ticks: no jump on enable
    CHECK(rig.driver->state().q[static_cast<size_t>(i)] == Approx(start[static_cast<size_t>(i)]).margin(0.003));
  }
  const auto g = rig.emu->view(7);
  CHECK(g.mode == x::kModeCurrentBasedPosition);
  CHECK(g.current_limit == static_cast<uint16_t>(std::lround(0.5 / x::kCurrentAmpPerUnit)));
  CHECK(g.goal_current == static_cast<int16_t>(std::lround(0.5 / x::kCurrentAmpPerUnit)));
  CHECK(rig.driver->state().fault_flags == 0);
}

TEST_CASE("serial: refuses to enable outside the limits", "[serial]") {
  SerialRig rig({0.0, 0.0, -2.7, 0.0, 0.0, 0.0});  // joint3 limit is +-2.5
  REQUIRE(rig.until(DriverState::kFault, 200));
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_JOINT_LIMIT));
  for (int i = 1; i <= 7; ++i) CHECK_FALSE(rig.emu->view(static_cast<uint8_t>(i)).torque);
}

TEST_CASE("serial: tracks position commands and the gripper", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  const std::vector<double> target = {0.2, -0.2, 0.25, 0.1, -0.1, 0.2};
  for (int k = 0; k < 400; ++k) {
    auto c = command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target);
    c.gripper = 0.75;
    rig.driver->set_command(c, rig.now);
    rig.cycle();
  }
  for (int i = 0; i < 6; ++i)
    CHECK(rig.driver->state().q[static_cast<size_t>(i)] == Approx(target[static_cast<size_t>(i)]).margin(0.01));
  CHECK(rig.driver->state().gripper == Approx(0.75).margin(0.02));
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->status(rig.now).motor_temperature[0] == 38.0);  // read every 100 cycles
}

TEST_CASE("serial: a lost status packet is retried, many in a row are a fault", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->drop_replies(3, 2);  // the sync read and its retry of one cycle
  rig.cycles(5);
  auto st = rig.driver->status(rig.now);
  CHECK(st.missing_replies == 1);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  rig.emu->drop_replies(3, 1);  // only the sync read: the retry recovers it
  rig.cycles(3);
  st = rig.driver->status(rig.now);
  CHECK(st.missing_replies == 1);
  rig.emu->drop_replies(3, -1);
  rig.cycles(8);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_MISSING_REPLY));
}

TEST_CASE("serial: corrupted CRCs are counted and retried", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->corrupt_crc(2, 1);
  rig.cycles(3);
  const auto& st = rig.driver->status(rig.now);
  CHECK(st.crc_errors == 1);
  CHECK(st.retries == 1);
  CHECK(st.missing_replies == 0);  // the retry got it
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
}

TEST_CASE("serial: a hardware error is read, faults, and only a recovery reboots", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->set_hardware_error(5, x::kHwOverload);
  rig.cycles(2);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_MOTOR));
  CHECK(rig.driver->status(rig.now).motor_error[4] == x::kHwOverload);
  rig.cycles(50);
  CHECK(rig.emu->view(5).reboots == 0);
  CHECK_FALSE(rig.emu->view(1).torque);  // damping hold, then torque off for all
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.emu->view(5).reboots == 1);
  CHECK(rig.emu->view(5).hardware_error == 0);
  CHECK(rig.emu->view(5).torque);
}

TEST_CASE("serial: position control rejects torque and velocity commands", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_TORQUE, {}), rig.now);
  rig.cycle();
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_REJECTED));
  rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_VELOCITY, {}), rig.now);
  CHECK(rig.driver->commands_rejected() == 2);
  rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {}), rig.now);
  rig.cycle();
  CHECK_FALSE(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_REJECTED));
}

TEST_CASE("serial: command expiry holds, recovery resumes", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 30; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {0.1, 0, 0, 0, 0, 0}), rig.now);
    rig.cycle();
  }
  rig.cycles(25);
  CHECK(rig.driver->driver_state() == DriverState::kDamping);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_TIMEOUT));
  const int32_t held = rig.emu->view(1).goal_position;
  rig.cycles(50);
  CHECK(rig.emu->view(1).goal_position == held);  // position control: hold where it was
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
}

TEST_CASE("serial: current control evaluates the MIT law and moves the joint", "[serial]") {
  SerialRig rig({}, "current");
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.emu->view(1).mode == x::kModeCurrent);
  CHECK(rig.emu->view(7).mode == x::kModeCurrentBasedPosition);
  for (int k = 0; k < 1500; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {0.2, 0, 0, 0, 0, 0}), rig.now);
    rig.cycle();
  }
  CHECK(rig.driver->state().q[0] == Approx(0.2).margin(0.03));
  CHECK(std::abs(rig.emu->view(1).goal_current) <= std::lround(2.0 / x::kCurrentAmpPerUnit));
}

TEST_CASE("serial: a stuck servo is a stall fault", "[serial]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->set_stuck(2, true);
  std::vector<double> target(6, 0.0);
  for (int k = 0; k < 400 && rig.driver->driver_state() == DriverState::kEnabled; ++k) {
    target[1] = std::min(1.0, target[1] + 0.003);
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target), rig.now);
    rig.cycle();
  }
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(rig.driver->status(rig.now).motor_error[1] == kMotorErrorStall);
}

TEST_CASE("serial: the backend pings servos and knows its wire bytes", "[serial]") {
  emu::DynamixelBusEmulator e({{1, 0.0}, {2, 0.0}});
  const std::string path = e.open_pty();
  std::thread t([&] { e.serve(); });
  {
    DynamixelBackendConfig c;
    c.servos = {DxlServo{1}, DxlServo{2}};
    c.reply_timeout_us = drivers::testing::kReplyTimeoutUs;
    c.retry_timeout_us = drivers::testing::kReplyTimeoutUs;
    DynamixelBackend b(std::make_unique<SerialPort>(path, SerialOptions{}), c);
    CHECK(b.ping(1) == 1020);
    CHECK(b.ping(2) == 1020);
    CHECK(b.ping(9) == -1);
    // 2 servos, position control: sync write 24 + sync read 16 + 2 x 21 status.
    CHECK(b.cycle_wire_bytes() == 24u + 16u + 42u);
  }
  e.stop();
  t.join();
}

TEST_CASE("serial: gap-driver-serial --help exits 0, bad config exits 2 naming the key", "[serial][app]") {
  using gap::testing::run_process;
  const std::string bin = std::string(GAP_BINARY_DIR) + "/bin/gap-driver-serial";
  CHECK(run_process(bin + " --help").code == 0);
  // With a config (a driver without one is refused before any key is read: test_tools_cli_contract).
  const auto bad = run_process(bin + " --config " + std::string(GAP_SOURCE_DIR) +
                               "/config/driver-serial.toml --set servo.control=\\\"torque\\\"");
  CHECK(bad.code == 2);
  CHECK_THAT(bad.output, Catch::Contains("servo.control"));
  CHECK(run_process(bin + " --config " + std::string(GAP_SOURCE_DIR) + "/config/driver-serial.toml --print-config").code == 0);
  // Position control takes no torque: gravity compensation "on" there is a config error.
  const auto grav = run_process(bin + " --config " + std::string(GAP_SOURCE_DIR) +
                                "/config/driver-serial.toml --set gravity.compensation=\\\"on\\\"");
  CHECK(grav.code == 2);
  CHECK_THAT(grav.output, Catch::Contains("gravity.compensation"));
}

TEST_CASE("serial: an ESTOP release with nothing latched does not freeze the arm", "[serial][release]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  auto follow = [&](int k) {
    std::vector<double> target(6, 0.0);
    target[0] = 0.2 * std::sin(0.02 * k);
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target), rig.now);
    rig.cycle();
    return target[0];
  };
  int k = 0;
  for (; k < 100; ++k) follow(k);
  rig.driver->set_estop(false);  // DriverNode's mapping of estop_t.engage = false
  rig.driver->request_recover();
  int32_t max_goal_error = 0;
  int not_enabled = 0;
  for (const int end = k + 200; k < end; ++k) {
    const double q = follow(k);
    not_enabled += rig.driver->driver_state() == DriverState::kEnabled ? 0 : 1;
    const auto goal = static_cast<int32_t>(std::lround(q / x::kPositionRadPerTick)) + x::kPositionCenterTick;
    max_goal_error = std::max(max_goal_error, std::abs(rig.emu->view(1).goal_position - goal));
  }
  CHECK(not_enabled == 0);
  CHECK(max_goal_error <= 1);  // every cycle's goal is the command's, not a frozen hold
  CHECK(rig.emu->view(1).torque);
}

TEST_CASE("serial: DAMPING in position control is compliant: a push is not pulled back", "[serial][damping]") {
  SerialRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 30; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {}), rig.now);
    rig.cycle();
  }
  rig.cycles(25);  // expiry 20 ms
  REQUIRE(rig.driver->driver_state() == DriverState::kDamping);
  // A 0.1 rad push by hand: the stiff hold pulled it back within 83 ms.
  const double pushed = rig.emu->view(3).q + 0.1;
  rig.emu->set_position(3, pushed);
  rig.cycles(200);
  CHECK(rig.emu->view(3).q == Approx(pushed).margin(0.005));
  // A kick is braked to a stop where it ends, not sprung back.
  rig.emu->set_velocity(2, 2.0);
  rig.cycles(100);
  CHECK(std::fabs(rig.emu->view(2).dq) < 0.01);
  CHECK(rig.emu->view(2).q > 0.005);
  CHECK(rig.emu->view(3).torque);  // still powered: damping, not off
  // The recovery makes it stiff again, holding where it was left.
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
  const double held = rig.emu->view(3).q;
  rig.emu->set_position(3, held + 0.1);
  rig.cycles(200);
  CHECK(rig.emu->view(3).q == Approx(held).margin(0.005));
}

TEST_CASE("serial: DAMPING in current control is tau = -kd dq", "[serial][damping]") {
  SerialRig rig({}, "current");
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 30; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {}), rig.now);
    rig.cycle();
  }
  rig.cycles(25);
  REQUIRE(rig.driver->driver_state() == DriverState::kDamping);
  const double pushed = rig.emu->view(3).q + 0.1;
  rig.emu->set_position(3, pushed);
  rig.emu->set_velocity(2, 1.0);
  rig.cycle();
  // Goal current from the driver's MIT law with kp 0: -damping_kd dq / torque constant.
  // (this cycle's write uses the velocity the last one read)
  const double dq = rig.driver->state().dq[1];
  REQUIRE(dq > 0.5);
  rig.cycle();
  const double expected = -1.0 * dq / 1.5 / x::kCurrentAmpPerUnit;  // damping_kd 1, 1.5 N m/A
  CHECK(std::fabs(rig.emu->view(2).goal_current - expected) <= 1.0);
  rig.cycles(200);
  CHECK(std::fabs(rig.emu->view(2).dq) < 0.01);                     // braked
  CHECK(rig.emu->view(3).q == Approx(pushed).margin(0.005));        // not pulled back
}
