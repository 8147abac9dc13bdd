// gap-driver-can: MIT-mode CAN actuators (CubeMars AK, Damiao DM-J, ...) -> ARM_STATE at the
// bus rate; ARM_COMMAND -> the actuators. See docs/drivers.md.
#include "driver_main.hpp"

namespace gd = gap::drivers;

static std::unique_ptr<gd::ArmDriver> make(const gd::CanDriverConfig& c, const gap::RobotModel& m,
                                           const std::string& source) {
  return gd::make_can_driver(c, m, source);  // the bus opened from the config
}

int main(int argc, char** argv) {
  return gd::driver_main<gd::CanDriverConfig>(
      argc, argv,
      {"gap-driver-can",
       "gap-driver-can: MIT-mode actuators on SocketCAN (can:IFACE) or an emulator socket (unix:PATH). Publishes "
       "ARM_STATE / DRIVER_STATUS, follows ARM_COMMAND; ESTOP release (engage=false) is the recovery command.",
       gd::bind_can_config, make});
}
