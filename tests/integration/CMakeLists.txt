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
  gap_add_test(test_auth_processes
    SOURCES test_auth_processes.cpp
    LIBS gap::tools
    LABELS integration auth
    TIMEOUT 180)
  add_dependencies(test_auth_processes gap-launch gap-sim gap-servo)
  # gap-estop against gap-sim + gap-servo with authentication on (docs/auth.md, "gap-estop").
  gap_add_test(test_estop_tool
    SOURCES test_estop_tool.cpp
    LIBS gap::common gap_test_support
    LABELS integration auth
    TIMEOUT 180)
  add_dependencies(test_estop_tool gap-estop gap-keygen gap-sim gap-servo)
endif()

# The hardware-shaped stacks as real processes over udpm (bus emulators for the arm, file and
# synthetic cameras, a scripted gamepad): docs/real-arm.md.
if(TARGET gap-emu-can AND TARGET gap-camera AND TARGET gap-infer)
  gap_add_test(test_hardware_loop
    SOURCES test_hardware_loop.cpp
    LIBS gap::common gap_test_support nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs
    LABELS integration
    TIMEOUT 300)
  add_dependencies(test_hardware_loop gap-emu-can gap-emu-dynamixel gap-driver-can gap-driver-serial gap-camera
                   gap-servo gap-teleop gap-record gap-train gap-train-policy gap-infer)
  gap_add_test(test_collection_launch
    SOURCES test_collection_launch.cpp
    LIBS gap::common
    LABELS integration
    TIMEOUT 240)
  add_dependencies(test_collection_launch gap-launch gap-emu-can gap-emu-dynamixel gap-driver-can gap-driver-serial
                   gap-camera gap-servo gap-teleop)
endif()

# Authentication on the arm drivers, checked at the emulated actuators (the bus emulators run
# in the test process): unsigned and replayed commands and releases change nothing.
if(TARGET gap-driver-can AND TARGET gap-driver-serial)
  gap_add_test(test_auth_drivers
    SOURCES test_auth_drivers.cpp
    LIBS gap_drivers_emu gap_test_support
    LABELS integration auth drivers
    TIMEOUT 240)
  add_dependencies(test_auth_drivers gap-driver-can gap-driver-serial gap-servo gap-estop gap-keygen)
endif()

# Live recordings are training data: gap-sim in real time with cameras + gap-servo + scripted
# gap-teleop (or gap-expert with gap-sim's auto-reset marks) recorded by gap-record ->
# gap-train dataset, the pairing checked against the log (docs/RECORDING.md).
if(TARGET gap_sim_bridge AND TARGET gap-teleop)
  gap_add_test(test_live_sim_recording
    SOURCES test_live_sim_recording.cpp
    LIBS gap::trainer_data gap_test_support nlohmann_json::nlohmann_json
    LABELS integration
    TIMEOUT 240)
  add_dependencies(test_live_sim_recording gap-sim gap-servo gap-teleop gap-expert gap-record gap-train)
endif()

# gap-collect --live and gap-eval --live under a narrowed [auth] policy, with keyless and
# disallowed senders on the same bus.
if(TARGET gap-eval AND TARGET gap-collect)
  gap_add_test(test_auth_collect_eval
    SOURCES test_auth_collect_eval.cpp
    LIBS gap::inference_eval gap::inference_torch gap_test_support nlohmann_json::nlohmann_json
    LABELS integration auth
    TIMEOUT 300)
  add_dependencies(test_auth_collect_eval gap-launch gap-sim gap-servo gap-expert gap-infer gap-collect gap-eval gap-keygen)
endif()

# Authenticated traffic through stock tools: lcm-logger, gap-train dataset, the Java types lcm-spy uses.
if(TARGET gap_trainer_data)
  gap_add_test(test_auth_tools
    SOURCES test_auth_tools.cpp
    LIBS gap::trainer_data
    LABELS integration auth
    TIMEOUT 120)
  add_dependencies(test_auth_tools gap_lcmtypes_jar)
endif()
