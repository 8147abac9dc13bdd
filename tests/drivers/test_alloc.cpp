// The driver cycle allocates nothing after start-up: gap_alloc_counter counts this thread's
// operator new and malloc calls while ArmDriver::cycle / set_command / status run (CAN and
// serial, enabled, following commands, and through a fault, damping and power-off).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdlib>
#include <new>
#include <optional>

#include "alloc_counter.hpp"
#include "driver_fixtures.hpp"
#include "gap/common/log.hpp"

using namespace gap;
using namespace gap::drivers;

namespace {
template <class Rig>
uint64_t count_cycles(Rig& rig, bool inject_fault) {
  gap::rt_log_start();
  REQUIRE(rig.until(DriverState::kEnabled));
  // Warm-up commands outside the count (the command copy is sized by the first one).
  auto c = drivers::testing::command_for(rig.driver->state(), arm_command_t::MODE_POSITION, {});
  rig.driver->set_command(c, rig.now);
  rig.cycle();
  gap::testing::AllocationCounter count;
  for (int k = 0; k < 500; ++k) {
    for (size_t i = 0; i < c.q.size(); ++i) c.q[i] = 0.1 * std::sin(0.01 * k + static_cast<double>(i));
    c.state_seq = rig.driver->state().seq;
    rig.driver->set_command(c, rig.now);
    rig.cycle();
    if (k % 100 == 0) (void)rig.driver->status(rig.now);
  }
  if (inject_fault) {
    rig.driver->request_stop();
    for (int k = 0; k < 100; ++k) rig.cycle();
  }
  return count.total();
}
}  // namespace

TEST_CASE("alloc: the CAN driver cycle allocates nothing", "[alloc]") {
  drivers::testing::CanRig rig;
  CHECK(count_cycles(rig, true) == 0);
  CHECK(rig.driver->stopped());
}

TEST_CASE("alloc: the CAN driver allocates nothing through faults and expiry", "[alloc]") {
  gap::rt_log_start();
  drivers::testing::CanRig rig;
  REQUIRE(rig.until(DriverState::kEnabled));
  auto c = drivers::testing::command_for(rig.driver->state(), arm_command_t::MODE_IMPEDANCE, {});
  rig.driver->set_command(c, rig.now);
  rig.cycle();
  std::optional<gap::testing::AllocationCounter> count(std::in_place);
  rig.cycles(40);                  // expiry -> damping (logs through rt_log)
  rig.driver->request_recover();
  rig.cycles(100);
  c.q[0] = std::nan("");
  rig.driver->set_command(c, rig.now);  // rejected
  rig.emu->drop_replies(1, -1);         // missing replies -> fault -> power off
  rig.cycles(40);
  const uint64_t allocations = count->total();
  count.reset();
  CHECK(allocations == 0);
  CHECK(rig.driver->driver_state() == DriverState::kFault);
}

TEST_CASE("alloc: the CAN driver with gravity compensation allocates nothing", "[alloc][gravity]") {
  // Under gravity (RNE every cycle), through tracking, an ESTOP released during its damping
  // (the ramp back up) and the safe stop.
  drivers::testing::CanRig rig({0.0, 0.5, -0.9, 0.0, -0.6, 0.0}, false, "AK80-9", true, true);
  REQUIRE(rig.driver->gravity_compensation());
  gap::rt_log_start();
  REQUIRE(rig.until(DriverState::kEnabled));
  std::optional<gap::testing::AllocationCounter> count(std::in_place);
  rig.cycles(100);
  rig.driver->set_estop(true);
  rig.cycles(5);
  rig.driver->set_estop(false);
  rig.driver->request_recover();
  rig.cycles(100);
  const uint64_t before_stop = count->total();
  CHECK(count_cycles(rig, true) == 0);
  count.reset();
  CHECK(before_stop == 0);
  CHECK(rig.driver->stopped());
}

TEST_CASE("alloc: the serial driver cycle allocates nothing", "[alloc]") {
  drivers::testing::SerialRig rig;
  CHECK(count_cycles(rig, true) == 0);
}

TEST_CASE("alloc: the counter counts", "[alloc]") {
  std::optional<gap::testing::AllocationCounter> count(std::in_place);
  auto* v = new std::vector<int>(100);
  void* volatile m = std::malloc(16);  // volatile: GCC may elide an unused malloc/free pair
  const uint64_t news = count->news(), mallocs = count->mallocs();
  count.reset();
  delete v;
  std::free(m);
  CHECK(news == 2);
  CHECK(mallocs == 1);
}
