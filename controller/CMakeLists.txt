# controller: gap-servo, the 1 kHz servo loop (docs/controller.md). Links gap::common only.
gap_add_library(controller
  SOURCES
    src/cartesian_guard.cpp
    src/chunk_buffer.cpp
    src/diff_ik.cpp
    src/servo_config.cpp
    src/servo_core.cpp
    src/servo_node.cpp
    src/trajectory.cpp
  PUBLIC_LIBS gap::common)

gap_add_executable(gap-servo SOURCES apps/gap_servo.cpp LIBS gap::controller)
