// gap-driver-can against the MIT bus emulator over a real socketpair: safe start, limits,
// expiry, every injected fault, recovery only on request.
#include <catch2/catch.hpp>

#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <fstream>

#include "driver_fixtures.hpp"
#include "run_process.hpp"

using namespace gap;
using namespace gap::drivers;
using drivers::testing::CanRig;
using drivers::testing::command_for;

namespace {
bool has(const arm_state_t& s, int32_t bit) { return (s.fault_flags & bit) != 0; }
}  // namespace

TEST_CASE("can: safe start reads with zero gains, ramps, and does not jump", "[can]") {
  const std::vector<double> start = {0.5, -0.4, 1.0, -2.0, 0.3, 2.5};
  CanRig rig(start);
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kEnabling);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_DISABLED));
  // Probe: zero gains.
  for (int i = 0; i < 6; ++i) CHECK(rig.driver->last_command(i).kp == 0.0);
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.driver->state().fault_flags == 0);
  rig.cycles(100);  // no command yet: holds where it started
  for (int i = 0; i < 6; ++i) {
    const auto v = rig.emu->view(i);
    CHECK(v.enabled);
    CHECK(v.enters == 1);
    CHECK(v.max_jump_on_enable < 0.01);  // the first stiff targets are where the joint is
    CHECK(v.q == Approx(start[static_cast<size_t>(i)]).margin(0.01));
    CHECK(rig.driver->state().q[static_cast<size_t>(i)] == Approx(start[static_cast<size_t>(i)]).margin(0.01));
  }
  // End-effector pose comes from the kinematics of the same description.
  const Kinematics kin(rig.model);
  JointVector q(6);
  for (int i = 0; i < 6; ++i) q[i] = rig.driver->state().q[static_cast<size_t>(i)];
  const auto tip = kin.forward(q);
  CHECK(rig.driver->state().ee_position[0] == Approx(tip.translation().x()).margin(1e-9));
}

TEST_CASE("can: refuses to enable when a joint starts outside its limits", "[can]") {
  CanRig rig({0.0, 2.3, 0.0, 0.0, 0.0, 0.0});  // joint2 limit is +-2.0
  REQUIRE(rig.until(DriverState::kFault, 200));
  rig.cycles(50);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_JOINT_LIMIT));
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_DISABLED));
  for (int i = 0; i < 6; ++i) {
    const auto v = rig.emu->view(i);
    CHECK_FALSE(v.enabled);
    CHECK(v.exits >= 1);
    CHECK(v.max_abs_p_cmd_enabled == 0.0);  // never a stiff command
  }
}

TEST_CASE("can: tracks position commands, clamps beyond limits again", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  std::vector<double> target = {0.2, -0.2, 0.25, 0.1, -0.1, 0.2};
  for (int k = 0; k < 600; ++k) {
    auto c = command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target);
    rig.driver->set_command(c, rig.now);
    rig.cycle();
  }
  for (int i = 0; i < 6; ++i) CHECK(rig.emu->view(i).q == Approx(target[static_cast<size_t>(i)]).margin(0.03));
  CHECK(rig.driver->state().command_seq >= 0);
  CHECK(rig.driver->commands_clamped() == 0);

  // Way beyond the URDF limit of joint1 (+-3.05) and of the position error bound.
  target[0] = 50.0;
  for (int k = 0; k < 3000; ++k) {
    auto c = command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target);
    c.tau.assign(6, 1e6);
    rig.driver->set_command(c, rig.now);
    rig.cycle();
    if (k == 0) CHECK(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_CLAMPED));
  }
  CHECK(rig.driver->commands_clamped() > 0);
  CHECK(rig.emu->view(0).max_abs_p_cmd_enabled <= 3.05 + 1e-3);
  CHECK(rig.emu->view(0).q <= 3.05 + 0.02);
}

TEST_CASE("can: impedance gains and torques are clamped to the limits", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 20; ++k) {
    auto c = command_for(rig.driver->state(), arm_command_t::MODE_IMPEDANCE, {});
    c.kp.assign(6, 1e5);
    c.kd.assign(6, 1e3);
    c.tau = {1e3, -1e3, 1e3, -1e3, 1e3, -1e3};
    rig.driver->set_command(c, rig.now);
    rig.cycle();
  }
  const auto& cmd = rig.driver->last_command(3);
  CHECK(cmd.kp <= 200.0);
  CHECK(cmd.kd <= 5.0);
  CHECK(std::fabs(cmd.tau) <= 15.0 + 1e-9);  // joint4 effort 15 N m
  CHECK(rig.emu->view(0).max_abs_tau_ff <= 18.0 + 0.01);
}

TEST_CASE("can: NaN commands are rejected and the previous one stays", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  auto good = command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {});
  rig.driver->set_command(good, rig.now);
  rig.cycle();
  auto bad = good;
  bad.q[2] = std::nan("");
  rig.driver->set_command(bad, rig.now);
  rig.cycle();
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_REJECTED));
  CHECK(rig.driver->commands_rejected() == 1);
  CHECK(std::isfinite(rig.driver->last_command(2).q));
  auto wrong = good;
  wrong.num_joints = 5;
  rig.driver->set_command(wrong, rig.now);
  CHECK(rig.driver->commands_rejected() == 2);
}

TEST_CASE("can: command expiry -> damping hold, latched until an explicit recovery", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 50; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {}), rig.now);
    rig.cycle();
  }
  rig.cycles(25);  // expiry 20 ms
  CHECK(rig.driver->driver_state() == DriverState::kDamping);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_COMMAND_TIMEOUT));
  CHECK(rig.driver->commands_expired() == 1);
  const auto v = rig.emu->view(0);
  CHECK(v.last.kp == 0.0);
  CHECK(v.last.kd > 0.0);
  CHECK(v.enabled);
  // Fresh commands do not resume motion by themselves.
  for (int k = 0; k < 100; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {}), rig.now);
    rig.cycle();
  }
  CHECK(rig.driver->driver_state() == DriverState::kDamping);
  CHECK(rig.emu->view(0).last.kp == 0.0);
  rig.driver->request_recover();
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kEnabling);
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.driver->latched_faults() == 0);
}

TEST_CASE("can: a few missing replies are flagged, N in a row are a fault", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->drop_replies(2, 3);
  bool flagged = false;
  for (int k = 0; k < 10; ++k) {
    rig.cycle();
    flagged = flagged || has(rig.driver->state(), arm_state_t::FAULT_MISSING_REPLY);
  }
  CHECK(flagged);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.driver->status(rig.now).missing_replies == 3);

  rig.emu->drop_replies(2, -1);
  rig.cycles(6);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK((rig.driver->latched_faults() & arm_state_t::FAULT_MISSING_REPLY) != 0);
  rig.cycles(60);
  for (int i = 0; i < 6; ++i) CHECK_FALSE(rig.emu->view(i).enabled);  // damping, then off
  CHECK(rig.driver->status(rig.now).motor_missing[2] > 5);
}

TEST_CASE("can: corrupted replies are counted and treated as missing", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->corrupt_replies(1, 2);
  rig.cycles(5);
  const auto& st = rig.driver->status(rig.now);
  CHECK(st.crc_errors == 2);
  CHECK(st.missing_replies == 2);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
}

TEST_CASE("can: an error frame is flagged and counted, bus-off is a fault", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->send_error_frame();
  bool flagged = false;
  for (int k = 0; k < 3; ++k) {
    rig.cycle();
    flagged = flagged || has(rig.driver->state(), arm_state_t::FAULT_BUS);
  }
  CHECK(flagged);
  CHECK(rig.driver->status(rig.now).error_frames == 1);
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK_FALSE(has(rig.driver->state(), arm_state_t::FAULT_BUS));

  rig.emu->bus_off();
  rig.cycles(3);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK((rig.driver->latched_faults() & arm_state_t::FAULT_BUS) != 0);
  rig.cycles(100);
  CHECK(rig.driver->driver_state() == DriverState::kFault);  // nothing automatic
  rig.emu->clear_bus_off();
  rig.cycles(100);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
}

TEST_CASE("can: an actuator's own error is a motor fault, recovery clears it", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->set_motor_error(4, 2);  // CubeMars: over-current
  rig.cycles(2);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_MOTOR));
  CHECK(rig.driver->status(rig.now).motor_error[4] == 2);
  rig.cycles(50);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_DISABLED));
  // While the actuator still reports it, a recovery attempt faults again.
  rig.driver->request_recover();
  rig.cycles(20);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  rig.emu->set_motor_error(4, 0);
  rig.cycles(50);
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.driver->status(rig.now).motor_error[4] == 0);
}

TEST_CASE("can: a stuck actuator is detected as a stall", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.emu->set_stuck(0, true);
  std::vector<double> target(6, 0.0);
  for (int k = 0; k < 400 && rig.driver->driver_state() == DriverState::kEnabled; ++k) {
    target[0] = std::min(1.0, target[0] + 0.003);  // a ramp the joint cannot follow
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target), rig.now);
    rig.cycle();
  }
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_MOTOR));
  CHECK(rig.driver->status(rig.now).motor_error[0] == kMotorErrorStall);
  // Targets stayed within max_position_error of where the joint was.
  CHECK(rig.emu->view(0).max_abs_p_cmd_enabled <= 0.3 + 1e-3);
}

TEST_CASE("can: ESTOP damps then switches off, release + recovery enables again", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.driver->set_estop(true);
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kDamping);
  CHECK(has(rig.driver->state(), arm_state_t::FAULT_ESTOP));
  rig.cycles(40);
  CHECK(rig.driver->driver_state() == DriverState::kDisabled);
  CHECK_FALSE(rig.emu->view(0).enabled);
  rig.driver->request_recover();  // refused while engaged
  rig.cycles(5);
  CHECK(rig.driver->driver_state() == DriverState::kDisabled);
  rig.driver->set_estop(false);
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
}

TEST_CASE("can: safe stop: damping, then exit motor mode", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.driver->request_stop();
  rig.cycle();
  CHECK(rig.driver->driver_state() == DriverState::kDamping);
  CHECK_FALSE(rig.driver->stopped());
  rig.cycles(30);
  CHECK(rig.driver->stopped());
  for (int i = 0; i < 6; ++i) CHECK_FALSE(rig.emu->view(i).enabled);
}

TEST_CASE("can: gripper as one more actuator", "[can]") {
  CanRig rig({}, true);
  REQUIRE(rig.until(DriverState::kEnabled));
  for (int k = 0; k < 800; ++k) {
    auto c = command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {});
    c.gripper = 0.8;
    rig.driver->set_command(c, rig.now);
    rig.cycle();
  }
  CHECK(rig.driver->state().gripper == Approx(0.8).margin(0.05));
  CHECK(rig.emu->view(6).q == Approx(0.8).margin(0.05));
}

TEST_CASE("can: DRIVER_STATUS carries counters and timing", "[can]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.cycles(100);
  const auto& st = rig.driver->status(rig.now);
  CHECK(st.driver == "can");
  CHECK(static_cast<int>(st.state) == int{driver_status_t::STATE_ENABLED});
  CHECK(st.cycles > 100);
  CHECK(st.tx_frames >= st.cycles * 6 - 100);
  CHECK(st.num_motors == 6);
  CHECK(st.cycle_hz > 900.0);  // synthetic clock: 1 ms a cycle
  CHECK(st.motor_temperature[0] == 35.0);
}

TEST_CASE("can: Damiao actuators (reply on master id, error nibble)", "[can]") {
  CanRig rig({0.1, 0.1, 0.1, 0.1, 0.1, 0.1}, false, "DM-J4310");
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.driver->state().q[0] == Approx(0.1).margin(0.01));
  rig.emu->set_motor_error(1, 0xA);
  rig.cycles(3);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
  CHECK(rig.driver->status(rig.now).motor_error[1] == 0xA);
  rig.emu->set_motor_error(1, 0);
  rig.cycles(40);
  rig.driver->request_recover();
  REQUIRE(rig.until(DriverState::kEnabled));
}

TEST_CASE("can: unix:PATH transport to an emulator listening on a socket", "[can]") {
  const std::string path = "/tmp/gap-test-can-" + std::to_string(::getpid()) + ".sock";
  const int lfd = emu::listen_seqpacket(path);
  std::vector<emu::EmuActuator> acts(6);
  for (int i = 0; i < 6; ++i) {
    acts[static_cast<size_t>(i)].can_id = static_cast<uint32_t>(i + 1);
    acts[static_cast<size_t>(i)].model = *mit::find_model("AK80-9");
  }
  emu::MitBusEmulator e(acts);
  auto transport = CanTransport::open("unix:" + path);
  const int cfd = ::accept(lfd, nullptr, nullptr);
  REQUIRE(cfd >= 0);
  e.attach(cfd);
  std::thread t([&] { e.serve(); });
  {
    CanDriverConfig c;
    c.safety = drivers::testing::test_safety();
    c.reply_timeout_us = drivers::testing::kReplyTimeoutUs;
    c.can_id = {1, 2, 3, 4, 5, 6};
    c.model = {"AK80-9"};
    c.gravity.compensation = "off";  // a weightless emulator
    const RobotModel model = drivers::testing::gap6();
    auto d = make_can_driver(c, model, "test", std::move(transport));
    int64_t now = 1000;
    for (int k = 0; k < 200 && d->driver_state() != DriverState::kEnabled; ++k) d->cycle(now += 1000);
    CHECK(d->driver_state() == DriverState::kEnabled);
    CHECK(d->backend().bus_name() == "unix:" + path);
  }
  e.stop();
  t.join();
  ::close(lfd);
  ::unlink(path.c_str());
}

TEST_CASE("can: config errors name the key", "[can][config]") {
  const RobotModel model = drivers::testing::gap6();
  CanDriverConfig c;
  c.can_id = {1, 2, 3};
  c.model = {"AK80-9"};
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
  try {
    make_can_driver(c, model, "x.toml", CanTransport::from_fd(sv[0], "p"));
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.key() == "joints.can_id");
  }
  c.can_id = {1, 2, 3, 4, 5, 6};
  c.model = {"AK99"};
  try {
    make_can_driver(c, model, "x.toml", CanTransport::from_fd(sv[1], "p"));
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.key() == "joints.model");
  }
  // Gravity compensation "on" needs inertias in the description.
  const std::string bare = R"(<robot name="bare"><link name="a"/><link name="b"/>
    <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
      <limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>)";
  const RobotModel weightless = RobotModel::from_urdf_string(bare, "a", "b");
  CanDriverConfig w;
  w.can_id = {1};
  w.model = {"AK80-9"};
  w.gravity.compensation = "on";
  int sw[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sw) == 0);
  try {
    make_can_driver(w, weightless, "x.toml", CanTransport::from_fd(sw[0], "p"));
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.key() == "gravity.compensation");
  }
  w.gravity.compensation = "auto";  // auto: off without inertias
  CHECK_FALSE(make_can_driver(w, weightless, "x.toml", CanTransport::from_fd(sw[1], "p"))->gravity_compensation());
  CHECK_THROWS_AS(CanTransport::open("can:nonexistent0"), TransportError);
  CHECK_THROWS_AS(CanTransport::open("bogus"), TransportError);
}

TEST_CASE("can: gap-driver-can --help exits 0, bad config exits 2 naming the key", "[can][app]") {
  using gap::testing::run_process;
  const std::string bin = std::string(GAP_BINARY_DIR) + "/bin/gap-driver-can";
  CHECK(run_process(bin + " --help").code == 0);
  const std::string cfg = "/tmp/gap-test-driver-can-" + std::to_string(::getpid()) + ".toml";
  {
    std::ofstream f(cfg);
    f << "[safety]\nrate_hz = -5\n";
  }
  const auto bad = run_process(bin + " --config " + cfg);
  CHECK(bad.code == 2);
  CHECK_THAT(bad.output, Catch::Contains("safety.rate_hz"));
  // The shipped config file is valid (checked with --print-config, no bus needed).
  CHECK(run_process(bin + " --config " + std::string(GAP_SOURCE_DIR) + "/config/driver-can.toml --print-config").code == 0);
  ::unlink(cfg.c_str());
}

TEST_CASE("can: joints split over two buses, a bus-off on one is a fault", "[can]") {
  const RobotModel model = drivers::testing::gap6();
  std::vector<std::unique_ptr<emu::MitBusEmulator>> buses;
  std::vector<std::unique_ptr<CanTransport>> transports;
  std::vector<std::thread> threads;
  for (int b = 0; b < 2; ++b) {
    int sv[2];
    REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
    std::vector<emu::EmuActuator> acts(3);
    for (int i = 0; i < 3; ++i) {
      acts[static_cast<size_t>(i)].can_id = static_cast<uint32_t>(i + 1);  // the same ids on both buses
      acts[static_cast<size_t>(i)].model = *mit::find_model("AK80-9");
      acts[static_cast<size_t>(i)].q0 = 0.1 * (3 * b + i);
    }
    buses.push_back(std::make_unique<emu::MitBusEmulator>(acts));
    buses.back()->attach(sv[1]);
    transports.push_back(CanTransport::from_fd(sv[0], "bus" + std::to_string(b)));
  }
  for (auto& e : buses) threads.emplace_back([&e] { e->serve(); });
  {
    CanDriverConfig c;
    c.safety = drivers::testing::test_safety();
    c.reply_timeout_us = drivers::testing::kReplyTimeoutUs;
    c.transport = "unix:/a,unix:/b";
    c.gravity.compensation = "off";  // weightless emulators
    c.can_id = {1, 2, 3, 1, 2, 3};
    c.bus = {0, 0, 0, 1, 1, 1};
    c.model = {"AK80-9"};
    auto d = make_can_driver(c, model, "test", std::move(transports));
    CHECK(d->backend().bus_name() == "bus0,bus1");
    int64_t now = 1000;
    for (int k = 0; k < 300 && d->driver_state() != DriverState::kEnabled; ++k) d->cycle(now += 1000);
    REQUIRE(d->driver_state() == DriverState::kEnabled);
    for (int i = 0; i < 6; ++i) CHECK(d->state().q[static_cast<size_t>(i)] == Approx(0.1 * i).margin(0.01));
    buses[1]->bus_off();
    for (int k = 0; k < 3; ++k) d->cycle(now += 1000);
    CHECK(d->driver_state() == DriverState::kFault);
    CHECK((d->latched_faults() & arm_state_t::FAULT_BUS) != 0);
    for (int k = 0; k < 40; ++k) d->cycle(now += 1000);
    CHECK_FALSE(buses[0]->view(0).enabled);  // the healthy bus is switched off too
  }
  for (auto& e : buses) e->stop();
  for (auto& t : threads) t.join();
}

TEST_CASE("can: a joint on a bus that is not configured is a config error", "[can][config]") {
  const RobotModel model = drivers::testing::gap6();
  CanDriverConfig c;
  c.transport = "unix:/a";
  c.can_id = {1, 2, 3, 4, 5, 6};
  c.bus = {0, 0, 0, 1, 1, 1};
  c.model = {"AK80-9"};
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
  ::close(sv[1]);
  try {
    make_can_driver(c, model, "x.toml", CanTransport::from_fd(sv[0], "p"));
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.key() == "joints.bus");
  }
}

TEST_CASE("can: auto_enable = false reads limp until the release", "[can]") {
  CanRig rig({0.3, 0.0, 0.0, 0.0, 0.0, 0.0}, false, "AK80-9", false);
  rig.cycles(300);
  CHECK(rig.driver->driver_state() == DriverState::kEnabling);
  CHECK((rig.driver->state().fault_flags & arm_state_t::FAULT_DISABLED) != 0);
  CHECK(rig.driver->state().q[0] == Approx(0.3).margin(0.01));
  CHECK(rig.emu->view(0).max_abs_p_cmd_enabled == 0.0);  // only zero-gain commands
  rig.driver->request_recover();  // what an ESTOP release does
  REQUIRE(rig.until(DriverState::kEnabled));
  CHECK(rig.driver->state().q[0] == Approx(0.3).margin(0.01));
}

namespace {
/// A slow sine on joint 1 (and fixed targets elsewhere), answered to the driver's last state.
void follow(CanRig& rig, int k) {
  std::vector<double> target(6, 0.0);
  target[0] = 0.1 * std::sin(0.01 * k);
  rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, target), rig.now);
  rig.cycle();
}
/// What DriverNode does with an ESTOP release (estop_t.engage = false).
void release(ArmDriver& d) {
  d.set_estop(false);
  d.request_recover();
}
}  // namespace

TEST_CASE("can: an ESTOP release with nothing latched changes neither the gains nor the motion", "[can][release]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  int k = 0;
  for (; k < 100; ++k) follow(rig, k);
  release(*rig.driver);  // nothing engaged, nothing latched
  double min_kp = 1e9, max_p_error = 0.0;
  int not_enabled = 0;
  for (const int end = k + 300; k < end; ++k) {
    follow(rig, k);
    not_enabled += rig.driver->driver_state() == DriverState::kEnabled ? 0 : 1;
    min_kp = std::min(min_kp, rig.driver->last_command(1).kp);
    // The command stream is followed every cycle, not ignored by a new safe start.
    max_p_error = std::max(max_p_error, std::fabs(rig.emu->view(0).last.p - 0.1 * std::sin(0.01 * k)));
  }
  CHECK(not_enabled == 0);
  CHECK(min_kp == 40.0);
  CHECK(max_p_error < 1e-3);  // the MIT packing's position step
  CHECK(rig.emu->view(1).enters == 1);
  CHECK(rig.emu->view(1).exits == 0);
}

TEST_CASE("can: ESTOP engaged and released before its first damping cycle keeps the arm stiff", "[can][release]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  int k = 0;
  for (; k < 100; ++k) follow(rig, k);
  rig.driver->set_estop(true);  // both in one batch of ESTOP messages
  release(*rig.driver);
  double min_kp = 1e9;
  for (const int end = k + 300; k < end; ++k) {
    follow(rig, k);
    min_kp = std::min(min_kp, rig.driver->last_command(1).kp);
  }
  CHECK(min_kp == 40.0);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.emu->view(1).exits == 0);
}

TEST_CASE("can: a release during the ESTOP's damping resumes from there without a power cycle", "[can][release]") {
  CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  int k = 0;
  for (; k < 100; ++k) follow(rig, k);
  rig.driver->set_estop(true);
  rig.cycles(5);  // stop_damping_s 20 ms: still damping
  REQUIRE(rig.driver->driver_state() == DriverState::kDamping);
  release(*rig.driver);
  // Gains only go up from where the damping left them: no new zero-gain probe.
  double last_kp = -1.0;
  bool monotonic = true;
  for (int c = 0; c < 80; ++c) {
    rig.cycle();
    const double kp = rig.driver->last_command(1).kp;
    monotonic = monotonic && kp >= last_kp;
    last_kp = kp;
  }
  CHECK(monotonic);
  CHECK(last_kp == 40.0);
  CHECK(rig.driver->driver_state() == DriverState::kEnabled);
  CHECK(rig.emu->view(1).exits == 0);
  CHECK(rig.emu->view(1).enters == 1);
}

namespace {
const std::vector<double> kLoaded = {0.0, 0.5, -0.9, 0.0, -0.6, 0.0};  // forearm out: joints 2-5 loaded
constexpr double kTauStep = 36.0 / 4095.0;                              // AK80-9 torque packing step

/// Largest |q - q0| over the joints right now.
double away_from(CanRig& rig, const std::vector<double>& q0) {
  double d = 0.0;
  for (int i = 0; i < 6; ++i) d = std::max(d, std::fabs(rig.emu->view(i).q - q0[static_cast<size_t>(i)]));
  return d;
}
std::vector<double> emu_q(CanRig& rig) {
  std::vector<double> q;
  for (int i = 0; i < 6; ++i) q.push_back(rig.emu->view(i).q);
  return q;
}
/// Largest |tau_ff sent - g(q measured)| over the joints.
double gravity_error(CanRig& rig) {
  const Dynamics dyn(rig.model);
  JointVector q(6), g;
  for (int i = 0; i < 6; ++i) q[i] = rig.driver->state().q[static_cast<size_t>(i)];
  dyn.gravity(q, &g);
  double e = 0.0;
  for (int i = 0; i < 6; ++i) e = std::max(e, std::fabs(rig.emu->view(i).last.tau - g[i]));
  return e;
}
}  // namespace

TEST_CASE("can: under gravity the hold and the damping after command expiry do not let the arm sag", "[can][gravity]") {
  CanRig rig(kLoaded, false, "AK80-9", true, true);
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.cycles(50);
  CHECK(away_from(rig, kLoaded) < 0.005);  // the ramp and the hold carry the arm's weight
  for (int k = 0; k < 50; ++k) {
    rig.driver->set_command(command_for(rig.driver->state(), arm_command_t::MODE_POSITION, kLoaded), rig.now);
    rig.cycle();
  }
  CHECK(away_from(rig, kLoaded) < 0.005);
  rig.cycles(25);  // expiry 20 ms
  REQUIRE(rig.driver->driver_state() == DriverState::kDamping);
  const std::vector<double> q0 = emu_q(rig);
  double sag = 0.0, ff_error = 0.0;
  for (int k = 0; k < 500; ++k) {  // half a second of damping
    rig.cycle();
    sag = std::max(sag, away_from(rig, q0));
    ff_error = std::max(ff_error, gravity_error(rig));
  }
  CHECK(rig.emu->view(1).last.kp == 0.0);  // still damping: no stiffness
  // Not zero even for a weightless joint: "zero torque" packs to -0.0044 N m (code 2047 of
  // 4095), which moves a joint of this emulator (almost no friction) ~8 mrad in 0.5 s of
  // damping. Without compensation the arm falls 0.6 rad onto its stops.
  CHECK(sag < 0.02);
  CHECK(ff_error < 2.0 * kTauStep);  // the feed-forward is RNE gravity at the measured pose
  CHECK(std::fabs(rig.emu->view(1).gravity) > 5.0);  // and the emulated arm is really loaded
}

TEST_CASE("can: ESTOP damping under gravity holds the pose until the power stage is off", "[can][gravity]") {
  CanRig rig(kLoaded, false, "AK80-9", true, true);
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.cycles(20);
  const std::vector<double> q0 = emu_q(rig);
  rig.driver->set_estop(true);
  double sag = 0.0;
  while (rig.emu->view(1).enabled) {
    rig.cycle();
    sag = std::max(sag, away_from(rig, q0));
  }
  CHECK(sag < 0.002);
}

TEST_CASE("can: re-enabling a loaded arm after a power-off does not drop it", "[can][gravity][release]") {
  CanRig rig(kLoaded, false, "AK80-9", true, true);
  REQUIRE(rig.until(DriverState::kEnabled));
  rig.driver->set_estop(true);
  REQUIRE(rig.until(DriverState::kDisabled));
  // Off: the emulated arm only moves in motor mode (as if braked, or held by the operator).
  const std::vector<double> q0 = emu_q(rig);
  release(*rig.driver);
  double drop = 0.0;
  for (int k = 0; k < 300 && rig.driver->driver_state() != DriverState::kEnabled; ++k) {
    rig.cycle();
    drop = std::max(drop, away_from(rig, q0));
  }
  REQUIRE(rig.driver->driver_state() == DriverState::kEnabled);
  rig.cycles(50);
  drop = std::max(drop, away_from(rig, q0));
  CHECK(drop < 0.005);  // through the zero-gain probe and the ramp
  CHECK(rig.emu->view(1).enters == 2);
}
