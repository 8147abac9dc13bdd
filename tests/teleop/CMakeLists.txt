# Teleop tests: devices from recorded streams and ptys, the node over memq:// with a fake
# arm, gap-teleop's exit codes, the allocation count, and teleop + gap-servo + gap-sim.
gap_add_test(test_teleop_node
  SOURCES test_teleop_node.cpp
  LIBS gap::teleop)
gap_add_test(test_teleop_devices
  SOURCES test_teleop_devices.cpp
  LIBS gap::teleop)
