// Authenticated channels on the arm drivers, judged where it matters: at the emulated
// actuators. gap-driver-can (against an MIT bus emulator) and gap-driver-serial (against a
// Dynamixel emulator) run as real processes with gap-servo over udpm, authentication on (a
// key made by gap-keygen; ARM_COMMAND only from "servo", POLICY_ACTION only from "expert").
// The emulator runs in this test process, so the test reads what each actuator received:
//   - unsigned ARM_COMMANDs (a joint target 0.12 rad off) at 2 kHz: no joint moves, no
//     actuator target changes; the same commands signed as "servo" do move the joint (the
//     driver acts on what a valid MAC says: the refusal above was the authentication's);
//   - a keyed chunk stream from "expert": the servo moves the arm, the joints follow;
//   - the servo's own signed commands of that motion, replayed byte for byte: nothing moves;
//   - `gap-estop` without a key: every actuator switched off; an unsigned `gap-estop
//     --release`: refused (exit 1), still off; a signed release: the driver's safe start
//     switches them on again.
// The driver's AUTH_STATUS counts each refusal by its reason.
#include <catch2/catch.hpp>

#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <sys/socket.h>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/servo_status_t.hpp>
#include <lcm/lcm-cpp.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <thread>

#include "auth_rig.hpp"
#include "emu/dynamixel_bus_emulator.hpp"
#include "emu/mit_bus_emulator.hpp"
#include "gap/auth/auth.hpp"
#include "gap/common/dynamics.hpp"
#include "gap/common/robot_model.hpp"

using namespace gap::testing;
namespace emu = gap::drivers::emu;

namespace {

constexpr int kJoints = 6;
const std::vector<double> kStart = {0.0, 0.5, -0.9, 0.0, -0.6, 0.0};

/// The serving thread gets SCHED_FIFO where allowed: on this shared 2-core VM a starved
/// emulator looks like missing replies, which faults the arm and says nothing about auth.
void make_fifo(std::thread& t) {
  sched_param p{};
  p.sched_priority = 79;
  (void)pthread_setschedparam(t.native_handle(), SCHED_FIFO, &p);
}

/// What the emulated arm shows: joint positions, the targets its actuators were last given,
/// whether every joint actuator is switched on.
struct EmulatedArm {
  virtual ~EmulatedArm() = default;
  virtual std::vector<double> q() const = 0;
  virtual std::vector<double> target() const = 0;
  virtual bool powered() const = 0;
  virtual bool all_off() const = 0;
  virtual std::vector<std::string> driver_args() const = 0;
  virtual std::string driver() const = 0;
};

/// gap-emu-can's bus (same gravity and joint stops) behind a listening socket.
class CanArm : public EmulatedArm {
 public:
  explicit CanArm(const std::string& path) : path_(path) {
    const gap::RobotModel model = gap::RobotModel::load(kSrc + "robots/gap6/robot.toml");
    std::vector<emu::EmuActuator> acts;
    for (int i = 0; i < kJoints; ++i) {
      emu::EmuActuator a;
      a.can_id = static_cast<uint32_t>(i + 1);
      a.model = *gap::drivers::mit::find_model("AK80-9");
      a.q0 = kStart[static_cast<size_t>(i)];
      a.lower = model.joint(i).limits.lower;
      a.upper = model.joint(i).limits.upper;
      acts.push_back(a);
    }
    bus_ = std::make_unique<emu::MitBusEmulator>(acts);
    bus_->set_gravity(gap::Dynamics(model));
    lfd_ = emu::listen_seqpacket(path_);
    thread_ = std::thread([this] {
      while (!stop_) {
        pollfd p{lfd_, POLLIN, 0};
        if (::poll(&p, 1, 100) <= 0) continue;
        const int c = ::accept(lfd_, nullptr, nullptr);
        if (c < 0) continue;
        bus_->attach(c);
        break;
      }
      if (!stop_) bus_->serve();
    });
    make_fifo(thread_);
  }
  ~CanArm() override {
    stop_ = true;
    bus_->stop();
    thread_.join();
    ::close(lfd_);
    ::unlink(path_.c_str());
  }
  std::vector<double> q() const override {
    std::vector<double> v;
    for (int i = 0; i < kJoints; ++i) v.push_back(bus_->view(i).q);
    return v;
  }
  std::vector<double> target() const override {
    std::vector<double> v;
    for (int i = 0; i < kJoints; ++i) v.push_back(bus_->view(i).last.p);
    return v;
  }
  bool powered() const override {
    for (int i = 0; i < kJoints; ++i)
      if (!bus_->view(i).enabled) return false;
    return true;
  }
  bool all_off() const override {
    for (int i = 0; i < kJoints; ++i)
      if (bus_->view(i).enabled) return false;
    return true;
  }
  std::string driver() const override { return "gap-driver-can"; }
  std::vector<std::string> driver_args() const override {
    return {"--config", kSrc + "config/driver-can.toml", "--set", "bus.transport=\"unix:" + path_ + "\""};
  }

 private:
  std::string path_;
  std::unique_ptr<emu::MitBusEmulator> bus_;
  int lfd_ = -1;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

/// gap-emu-dynamixel's bus (ids 1-6 the joints, 7 the gripper) on a pty behind `link`.
class SerialArm : public EmulatedArm {
 public:
  explicit SerialArm(const std::string& link) : link_(link) {
    std::vector<emu::EmuServo> servos;
    for (int i = 0; i < kJoints; ++i) servos.push_back({static_cast<uint8_t>(i + 1), kStart[static_cast<size_t>(i)]});
    servos.push_back({7, 0.0});
    bus_ = std::make_unique<emu::DynamixelBusEmulator>(servos);
    bus_->open_pty(link_);
    thread_ = std::thread([this] { bus_->serve(); });
    make_fifo(thread_);
  }
  ~SerialArm() override {
    bus_->stop();
    thread_.join();
    ::unlink(link_.c_str());
  }
  std::vector<double> q() const override {
    std::vector<double> v;
    for (int i = 0; i < kJoints; ++i) v.push_back(bus_->view(static_cast<uint8_t>(i + 1)).q);
    return v;
  }
  std::vector<double> target() const override {
    std::vector<double> v;
    for (int i = 0; i < kJoints; ++i)
      v.push_back((bus_->view(static_cast<uint8_t>(i + 1)).goal_position - 2048) *
                  gap::drivers::dxl::xseries::kPositionRadPerTick);
    return v;
  }
  bool powered() const override {
    for (int i = 0; i < kJoints; ++i)
      if (!bus_->view(static_cast<uint8_t>(i + 1)).torque) return false;
    return true;
  }
  bool all_off() const override {
    for (int i = 0; i < kJoints; ++i)
      if (bus_->view(static_cast<uint8_t>(i + 1)).torque) return false;
    return true;
  }
  std::string driver() const override { return "gap-driver-serial"; }
  std::vector<std::string> driver_args() const override {
    return {"--config", kSrc + "config/driver-serial.toml", "--set", "bus.port=\"" + link_ + "\""};
  }

 private:
  std::string link_;
  std::unique_ptr<emu::DynamixelBusEmulator> bus_;
  std::thread thread_;
};

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double m = 0.0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

/// Raw datagrams of one channel, byte for byte (the replay attacker's recording).
struct RawCapture {
  void on_raw(const lcm::ReceiveBuffer* rbuf, const std::string&) {
    if (!recording || frames.size() >= 4000) return;
    const auto* d = static_cast<const uint8_t*>(rbuf->data);
    frames.emplace_back(d, d + rbuf->data_size);
  }
  bool recording = false;
  std::vector<std::vector<uint8_t>> frames;
};

void run_arm(EmulatedArm& arm, const std::string& name, int salt) {
  AuthKeyDir keys("auth-" + name);
  const std::string url = hw_url(200 + salt);
  const std::string policy =
      "key_file=" + keys.key + ";status_ms=200;channel.POLICY_ACTION=expert;channel.ARM_COMMAND=servo";
  auto log = [&](const std::string& n) { return keys.file(n + ".log"); };
  const bool fifo = std::system("chrt -f 1 true > /dev/null 2>&1") == 0;
  // Relaxed bus timing and a 5 s command expiry, as in test_hardware_loop: under load even
  // SCHED_FIFO processes here saw loopback datagrams held back for 500 ms.
  std::vector<std::string> dargs = {kBin + arm.driver(), "--lcm-url", url, "--set", "safety.ramp_s=0.2", "--set",
                                    "safety.stop_damping_s=0.1", "--set", "bus.reply_timeout_us=20000", "--set",
                                    "safety.missing_limit=50", "--set", "safety.command_expiry_ms=5000"};
  for (const auto& a : arm.driver_args()) dargs.push_back(a);
  if (fifo) dargs.push_back("--realtime");
  auto driver = spawn_env(dargs, log("driver"), auth_env(policy, "driver"));
  std::vector<std::string> sargs = {kBin + "gap-servo", "--config", kSrc + "config/servo.toml", "--lcm-url", url,
                                    "--set", "servo.watchdog_ms=1000"};
  if (fifo) sargs.push_back("--realtime");
  auto servo = spawn_env(sargs, log("servo"), auth_env(policy, "servo"));

  // This test: the keyed expert (chunks; also, for the control, commands signed as "servo"),
  // and an attacker without the key.
  auto parsed = gap::auth::Policy::parse(policy);
  parsed.status_us = 0;
  auto ctx = std::make_shared<gap::auth::Context>(parsed, std::make_shared<gap::auth::KeyRing>(keys.key, parsed.grace_us),
                                                  "expert");
  gap::LcmNode keyed(url, ctx);
  gap::LcmNode attacker(url, nullptr);
  gap::LatestSubscription<gap::arm_state_t> state(keyed, gap::channels::kArmState);
  gap::LatestSubscription<gap::servo_status_t> status(keyed, gap::channels::kServoStatus);
  AuthStatusBook book(keyed);
  gap::Publisher<gap::action_chunk_t> chunks(keyed, gap::channels::kPolicyAction, 16384);
  gap::Publisher<gap::arm_command_t> forged(keyed, gap::channels::kArmCommand);
  forged.sign_as("servo");
  gap::Publisher<gap::arm_command_t> unsigned_cmd(attacker, gap::channels::kArmCommand);
  RawCapture capture;
  lcm::Subscription* cap_sub = attacker.lcm().subscribe(gap::channels::kArmCommand, &RawCapture::on_raw, &capture);
  cap_sub->setQueueCapacity(5000);
  REQUIRE(chunks.signs());
  REQUIRE(forged.signs());
  REQUIRE_FALSE(unsigned_cmd.signs());

  auto pump = [&] {
    keyed.handle_for(5);
    attacker.handle_pending();
  };
  auto spin_until = [&](const std::function<bool()>& pred, double s) {
    const int64_t end = gap::monotonic_us() + static_cast<int64_t>(s * 1e6);
    while (gap::monotonic_us() < end && !pred()) pump();
    return pred();
  };
  auto spin = [&](double s) { spin_until([] { return false; }, s); };
  auto arm_ok = [&] { return state.latest() != nullptr && state.latest()->fault_flags == 0; };
  const bool up = spin_until([&] { return arm_ok() && arm.powered() && status.latest() != nullptr && book.heard("driver"); }, 60);
  INFO("driver log:\n" << hw_read(log("driver")) << "\nservo log:\n" << hw_read(log("servo")));
  REQUIRE(up);
  spin(0.5);  // the ramp is over; the servo holds

  // A joint target 0.12 rad off on the wrist, at about 2 kHz for 1 s, from `pub`; the largest
  // deviation of a joint and of an actuator target from where they were.
  auto flood = [&](gap::Publisher<gap::arm_command_t>& pub) {
    const std::vector<double> q0 = arm.q(), t0 = arm.target();
    gap::arm_command_t c{};
    c.mode = gap::arm_command_t::MODE_POSITION;
    c.num_joints = kJoints;
    c.q = state.latest()->q;
    c.q[5] += 0.12;
    c.dq.assign(kJoints, 0.0);
    c.tau.assign(kJoints, 0.0);
    c.kp.assign(kJoints, 0.0);
    c.kd.assign(kJoints, 0.0);
    c.gripper = 0.5;
    double dq = 0.0, dt = 0.0;
    int64_t sent = 0;
    const int64_t end = gap::monotonic_us() + 1000000;
    while (gap::monotonic_us() < end) {
      c.utime = state.latest()->utime;
      c.state_seq = state.latest()->seq;
      if (pub.publish(&c) == 0) ++sent;
      ::usleep(500);
      keyed.handle_pending();
      attacker.handle_pending();
      if (sent % 8 != 0) continue;  // the emulator's lock is also its serving thread's: look every 4 ms
      dq = std::max(dq, max_abs_diff(arm.q(), q0));
      dt = std::max(dt, max_abs_diff(arm.target(), t0));
    }
    return std::array<double, 3>{dq, dt, static_cast<double>(sent)};
  };
  const auto before_flood = book.of("driver");
  const auto unkeyed = flood(unsigned_cmd);
  CHECK(unkeyed[0] < 0.01);
  CHECK(unkeyed[1] < 0.005);
  spin(0.5);
  const auto after_flood = book.of("driver");
  CHECK(after_flood.rejected_unsigned - before_flood.rejected_unsigned >= 100);
  // Control: the same commands with a valid MAC as "servo" do reach the actuators.
  const auto control = flood(forged);
  CHECK(control[0] > 0.03);
  spin_until([&] { return max_abs_diff(arm.q(), arm.target()) < 0.01; }, 5);  // back on the servo's hold

  // The keyed expert moves the arm through the servo; the servo's commands are recorded.
  const Eigen::Vector3d ee0(state.latest()->ee_position[0], state.latest()->ee_position[1], state.latest()->ee_position[2]);
  const std::vector<double> q_before_motion = arm.q();
  capture.recording = true;
  const int64_t t0 = gap::monotonic_us();
  int64_t next = 0;
  auto tool = [&] {
    const auto* s = state.latest();
    return Eigen::Vector3d(s->ee_position[0], s->ee_position[1], s->ee_position[2]);
  };
  spin_until([&] {
    if (gap::monotonic_us() >= next) {
      next = gap::monotonic_us() + 100000;
      const gap::arm_state_t& s = *state.latest();
      const double el = static_cast<double>(gap::monotonic_us() - t0) * 1e-6;
      gap::action_chunk_t c{};
      c.utime = c.obs_utime = s.utime;
      c.horizon = 9;
      c.dt = 0.1;
      c.kind = gap::action_chunk_t::KIND_EE_ABSOLUTE;
      c.session = 5;
      c.source = "test";
      for (int i = 0; i < 9; ++i) {
        const Eigen::Vector3d p = ee0 + Eigen::Vector3d(0.0, std::min(0.06, 0.05 * (el + 0.1 * (i + 1))), 0.0);
        c.position.push_back({p.x(), p.y(), p.z()});
        c.orientation.push_back({s.ee_orientation[0], s.ee_orientation[1], s.ee_orientation[2], s.ee_orientation[3]});
        c.gripper.push_back(1.0);
      }
      chunks.publish(&c);
    }
    return (tool() - ee0).norm() > 0.05;
  }, 20);
  capture.recording = false;
  const double ee_moved = (tool() - ee0).norm();
  const double q_moved = max_abs_diff(arm.q(), q_before_motion);
  CHECK(ee_moved > 0.05);
  CHECK(q_moved > 0.03);
  spin_until([&] { return status.latest()->state == +gap::servo_status_t::STATE_HOLDING; }, 5);
  spin(0.3);

  // Replay: the servo's own signed commands of the motion, resent as they were.
  const std::vector<double> q1 = arm.q(), t1 = arm.target();
  REQUIRE(capture.frames.size() > 100);
  const auto before_replay = book.of("driver");
  double replay_dq = 0.0, replay_dt = 0.0;
  size_t replayed = 0;
  const int64_t replay_end = gap::monotonic_us() + 1000000;
  while (gap::monotonic_us() < replay_end) {
    const auto& f = capture.frames[replayed++ % capture.frames.size()];
    attacker.lcm().publish(gap::channels::kArmCommand, f.data(), static_cast<unsigned int>(f.size()));
    ::usleep(500);
    keyed.handle_pending();
    attacker.handle_pending();
    if (replayed % 8 != 0) continue;
    replay_dq = std::max(replay_dq, max_abs_diff(arm.q(), q1));
    replay_dt = std::max(replay_dt, max_abs_diff(arm.target(), t1));
  }
  // The targets are what a replay would change (back along the recorded motion, up to
  // q_moved away); the joints may still settle by a few mrad after the motion.
  CHECK(replay_dt < 0.005);
  CHECK(replay_dq < 0.02);
  spin(0.5);
  const auto after_replay = book.of("driver");
  const int64_t replay_refused = (after_replay.rejected_replay - before_replay.rejected_replay) +
                                 (after_replay.rejected_stale - before_replay.rejected_stale);
  CHECK(replay_refused >= 100);

  // gap-estop without a key: every actuator off. An unsigned release: refused, still off.
  const ToolRun engage = run_pumping({kBin + "gap-estop", "--lcm-url", url}, log("engage"), child_env(), pump);
  INFO(engage.output);
  CHECK(engage.code == 0);
  CHECK(spin_until([&] { return arm.all_off(); }, 20));
  CHECK((state.latest()->fault_flags & gap::arm_state_t::FAULT_ESTOP) != 0);
  spin(0.5);
  const auto before_refused = book.of("driver");
  bool powered_while_refused = false;
  const ToolRun refused = run_pumping({kBin + "gap-estop", "--release", "--wait", "2", "--lcm-url", url}, log("release1"),
                                      child_env(), [&] {
                                        pump();
                                        powered_while_refused = powered_while_refused || !arm.all_off();
                                      });
  INFO(refused.output);
  CHECK(refused.code == 1);
  spin_until([&] {
    powered_while_refused = powered_while_refused || !arm.all_off();
    return false;
  }, 1.0);
  CHECK_FALSE(powered_while_refused);
  CHECK((state.latest()->fault_flags & gap::arm_state_t::FAULT_ESTOP) != 0);
  const auto after_refused = book.of("driver");
  CHECK(after_refused.rejected_unsigned - before_refused.rejected_unsigned >= 1);
  CHECK(after_refused.fail_safe_accepted == before_refused.fail_safe_accepted);  // a release is no engage
  // The signed release: the driver's safe start switches them on again.
  const ToolRun release = run_pumping({kBin + "gap-estop", "--release", "--key", keys.key, "--sender", "operator",
                                       "--wait", "10", "--lcm-url", url},
                                      log("release2"), child_env(), pump);
  INFO(release.output);
  CHECK(release.code == 0);
  CHECK(spin_until([&] { return arm.powered() && arm_ok(); }, 30));

  spin(0.5);
  const auto d = book.of("driver"), sv = book.of("servo");
  std::printf("%s: unsigned ARM_COMMAND x%.0f: joints moved %.5f rad, targets %.5f rad; signed as servo x%.0f: %.4f rad; "
              "keyed chunks: tool %.4f m, joints %.4f rad; replay x%zu of %zu recorded: joints %.5f rad, targets %.5f rad\n"
              "  %s\n  %s\n",
              name.c_str(), unkeyed[2], unkeyed[0], unkeyed[1], control[2], control[0], ee_moved, q_moved, replayed,
              capture.frames.size(), replay_dq, replay_dt, auth_line(d).c_str(), auth_line(sv).c_str());
  CHECK(d.fail_safe_accepted >= 1);
  CHECK(d.messages_verified > 1000);
  attacker.lcm().unsubscribe(cap_sub);
  CHECK(servo->stop(SIGTERM, 20) == 0);
  CHECK(driver->stop(SIGTERM, 20) == 0);
}

}  // namespace

TEST_CASE("auth drivers: gap-driver-can ignores unsigned and replayed commands and releases and follows the keyed servo", "[auth][drivers][processes]") {
  const std::string sock = "/tmp/gap-test-auth-can-" + std::to_string(::getpid()) + ".sock";
  CanArm arm(sock);
  run_arm(arm, "can", 1);
}

TEST_CASE("auth drivers: gap-driver-serial ignores unsigned and replayed commands and releases and follows the keyed servo", "[auth][drivers][processes]") {
  const std::string link = "/tmp/gap-test-auth-dxl-" + std::to_string(::getpid());
  SerialArm arm(link);
  run_arm(arm, "serial", 2);
}
