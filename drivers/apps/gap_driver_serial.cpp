// gap-driver-serial: Dynamixel Protocol 2.0 servos (X series) -> ARM_STATE at the bus rate;
// ARM_COMMAND -> goal position / goal current. See docs/drivers.md.
#include "driver_main.hpp"

int main(int argc, char** argv) {
  namespace gd = gap::drivers;
  return gd::driver_main<gd::SerialDriverConfig>(
      argc, argv,
      {"gap-driver-serial",
       "gap-driver-serial: Dynamixel Protocol 2.0 servos on a tty or pty. Publishes ARM_STATE / DRIVER_STATUS, "
       "follows ARM_COMMAND; ESTOP release (engage=false) is the recovery command.",
       gd::bind_serial_config, gd::make_serial_driver});
}
