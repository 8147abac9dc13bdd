// The real binaries as separate processes over udpm: gap-emu-can + gap-driver-can, and
// gap-emu-dynamixel + gap-driver-serial. The driver must enable, answer ESTOP and its
// release, and stop cleanly (exit 0) on SIGTERM. Deadlines are generous (VM hiccups).
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <gap/arm_state_t.hpp>
#include <gap/estop_t.hpp>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"

namespace {

// A binary with stdin from /dev/null, stopped (SIGINT, then SIGKILL) if a check fails first.
std::unique_ptr<gap::ChildProcess> spawn(const std::vector<std::string>& argv) {
  gap::ChildSpec spec;
  spec.argv = argv;
  spec.stdin_null = true;
  return std::make_unique<gap::ChildProcess>(spec);
}

// SIGTERM, then its exit code (SIGKILL after 10 s: 137).
int stop(gap::ChildProcess& child) { return child.stop(SIGTERM, 10.0); }

bool wait_for(gap::LcmNode& node, gap::LatestSubscription<gap::arm_state_t>& sub,
              const std::function<bool(const gap::arm_state_t&)>& pred, double seconds) {
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
  while (gap::monotonic_us() < deadline) {
    node.handle_for(50);
    if (sub.latest() != nullptr && pred(*sub.latest())) return true;
  }
  return false;
}

void publish_estop(gap::LcmNode& node, bool engage) {
  gap::estop_t e;
  e.utime = 0;
  e.seq = 0;
  e.engage = engage;
  e.source = "test";
  e.reason = "test";
  node.lcm().publish(gap::channels::kEstop, &e);
}

void exercise(const std::string& url, gap::ChildProcess& driver) {
  gap::LcmNode node(url);
  gap::LatestSubscription<gap::arm_state_t> states(node, gap::channels::kArmState);
  CHECK(wait_for(node, states, [](const gap::arm_state_t& s) { return s.fault_flags == 0; }, 30.0));
  publish_estop(node, true);
  CHECK(wait_for(node, states, [](const gap::arm_state_t& s) {
    return (s.fault_flags & gap::arm_state_t::FAULT_ESTOP) && (s.fault_flags & gap::arm_state_t::FAULT_DISABLED);
  }, 20.0));
  publish_estop(node, false);  // the recovery command
  CHECK(wait_for(node, states, [](const gap::arm_state_t& s) { return s.fault_flags == 0; }, 30.0));
  CHECK(stop(driver) == 0);
}

std::string unique_url() {
  return "udpm://239.255.76.67:" + std::to_string(7800 + ::getpid() % 150) + "?ttl=0";
}

bool wait_path(const std::string& path, double seconds) {
  const int64_t deadline = gap::monotonic_us() + static_cast<int64_t>(seconds * 1e6);
  struct stat st {};
  while (gap::monotonic_us() < deadline) {
    if (::lstat(path.c_str(), &st) == 0) return true;
    ::usleep(20000);
  }
  return false;
}

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";
const std::string kSrc = std::string(GAP_SOURCE_DIR) + "/";

}  // namespace

TEST_CASE("processes: gap-emu-can + gap-driver-can over udpm", "[processes]") {
  const std::string sock = "/tmp/gap-test-emu-can-" + std::to_string(::getpid()) + ".sock";
  const std::string url = unique_url();
  const auto emu = spawn({kBin + "gap-emu-can", "--listen", sock, "--start", "0,0.5,-0.9,0,-0.6,0"});
  REQUIRE(wait_path(sock, 10.0));
  const auto driver = spawn({kBin + "gap-driver-can", "--config", kSrc + "config/driver-can.toml", "--lcm-url", url,
                              "--set", "bus.transport=\"unix:" + sock + "\"", "--set", "safety.ramp_s=0.2",
                              "--set", "safety.stop_damping_s=0.1", "--set", "bus.reply_timeout_us=20000",
                              "--set", "safety.missing_limit=50", "--log-level", "warn"});
  exercise(url, *driver);
  CHECK(stop(*emu) == 0);
}

TEST_CASE("processes: gap-emu-dynamixel + gap-driver-serial over udpm", "[processes]") {
  const std::string link = "/tmp/gap-test-emu-dxl-" + std::to_string(::getpid());
  const std::string url = unique_url();
  const auto emu = spawn({kBin + "gap-emu-dynamixel", "--link", link, "--start", "0,0.5,-0.9,0,-0.6,0,0"});
  REQUIRE(wait_path(link, 10.0));
  const auto driver = spawn({kBin + "gap-driver-serial", "--config", kSrc + "config/driver-serial.toml", "--lcm-url",
                              url, "--set", "bus.port=\"" + link + "\"", "--set", "safety.ramp_s=0.2",
                              "--set", "safety.stop_damping_s=0.1", "--set", "bus.reply_timeout_us=20000",
                              "--set", "safety.missing_limit=50", "--log-level", "warn"});
  exercise(url, *driver);
  CHECK(stop(*emu) == 0);
}
