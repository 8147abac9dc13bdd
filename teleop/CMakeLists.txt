# teleop: gap-teleop, teleoperation through gap-servo (docs/teleop.md). gap::common only:
# evdev records are read directly (no libevdev), the keyboard through termios.
gap_add_library(teleop
  SOURCES
    src/evdev_device.cpp
    src/keyboard_device.cpp
    src/teleop_config.cpp
    src/teleop_node.cpp
  PUBLIC_LIBS gap::common)

# The leader arm (a Dynamixel chain read with torque off) needs the drivers' bus code: a
# library of its own, so that gap::teleop stays on gap::common.
gap_add_library(teleop_leader
  SOURCES src/leader_arm_device.cpp
  PUBLIC_LIBS gap::teleop
  PRIVATE_LIBS gap::drivers)
gap_add_executable(gap-teleop SOURCES apps/gap_teleop.cpp LIBS gap::teleop gap::teleop_leader)
