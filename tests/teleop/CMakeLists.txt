# Teleop tests: devices from recorded streams and ptys, the node over memq:// with a fake
# arm, gap-teleop's exit codes, the allocation count, and teleop + gap-servo + gap-sim.
gap_add_test(test_teleop_node
  SOURCES test_teleop_node.cpp
  LIBS gap::teleop)
gap_add_test(test_teleop_devices
  SOURCES test_teleop_devices.cpp
  LIBS gap::teleop)
gap_add_test(test_teleop_app
  SOURCES test_teleop_app.cpp
  LIBS gap_test_support)
add_dependencies(test_teleop_app gap-teleop)
# Own binary: it replaces the global allocation functions.
gap_add_test(test_teleop_alloc
  SOURCES test_teleop_alloc.cpp
  LIBS gap::teleop gap_alloc_counter)
if(TARGET gap_sim_bridge)
  gap_add_test(test_teleop_servo_sim
    SOURCES test_teleop_servo_sim.cpp
    LIBS gap::teleop gap::controller gap::sim_bridge
    LABELS integration)
endif()
if(TARGET gap-sim)
  gap_add_test(test_teleop_processes
    SOURCES test_teleop_processes.cpp
    LIBS gap::teleop
    LABELS integration)
  add_dependencies(test_teleop_processes gap-teleop gap-sim gap-servo)
endif()
if(TARGET gap_drivers_emu)
  gap_add_test(test_teleop_leader
    SOURCES test_teleop_leader.cpp
    LIBS gap::teleop_leader gap_drivers_emu)
endif()
