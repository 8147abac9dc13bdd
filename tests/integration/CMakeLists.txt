# End-to-end tests across components, in one process over memq:// and in lockstep.
if(TARGET gap_sim_bridge)
  gap_add_test(test_servo_sim
    SOURCES test_servo_sim.cpp
    LIBS gap::controller gap::sim_bridge
    LABELS integration)
  # Authenticated channels: an attacker on the bus changes no command (docs/auth.md).
  gap_add_test(test_auth_servo_sim
    SOURCES test_auth_servo_sim.cpp
    LIBS gap::controller gap::sim_bridge
    LABELS integration auth)
endif()
