// gap-driver-can: MIT-mode CAN actuators (CubeMars AK, Damiao DM-J, ...) -> ARM_STATE at the
// bus rate; ARM_COMMAND -> the actuators. See docs/drivers.md.
#include "driver_main.hpp"

int main(int argc, char** argv) {
  using namespace gap::drivers;
  const DriverMain<CanDriverConfig> can{
      "gap-driver-can",
      "gap-driver-can: MIT-mode actuators on SocketCAN (can:IFACE) or an emulator socket "
      "(unix:PATH). Publishes ARM_STATE / DRIVER_STATUS, follows ARM_COMMAND; ESTOP "
      "release (engage=false) is the recovery command.",
      bind_can_config,
      [](const CanDriverConfig& c, const gap::RobotModel& m, const std::string& s) { return make_can_driver(c, m, s); }};
  return driver_main(argc, argv, can);
}
