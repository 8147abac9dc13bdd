# teleop: gap-teleop, teleoperation through gap-servo (docs/teleop.md). gap::common only:
# evdev records are read directly (no libevdev), the keyboard through termios.
gap_add_library(teleop
  SOURCES
    src/evdev_device.cpp
    src/keyboard_device.cpp
    src/teleop_config.cpp
    src/teleop_node.cpp
  PUBLIC_LIBS gap::common)
gap_add_executable(gap-teleop SOURCES apps/gap_teleop.cpp LIBS gap::teleop)
