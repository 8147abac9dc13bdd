# Controller tests: the pieces (trajectory, chunks, IK), the core state machine with
# synthetic sim-time states, the LCM node over memq://, and the allocation count.
gap_add_test(test_servo_core
  SOURCES test_servo_core.cpp
  LIBS gap::controller)
gap_add_test(test_diff_ik
  SOURCES test_diff_ik.cpp
  LIBS gap::controller)
gap_add_test(test_trajectory
  SOURCES test_trajectory.cpp
  LIBS gap::controller)
gap_add_test(test_chunk_buffer
  SOURCES test_chunk_buffer.cpp
  LIBS gap::controller)
gap_add_test(test_servo_property
  SOURCES test_servo_property.cpp
  LIBS gap::controller
  LABELS property)
# Own binary: it replaces the global allocation functions.
gap_add_test(test_servo_alloc
  SOURCES test_servo_alloc.cpp
  LIBS gap::controller gap_alloc_counter)
gap_add_test(test_servo_node
  SOURCES test_servo_node.cpp
  LIBS gap::controller)
gap_add_test(test_servo_config
  SOURCES test_servo_config.cpp
  LIBS gap::controller)
# Own binary: links the allocation counter (replaced global allocation functions).
gap_add_test(test_cartesian_guard
  SOURCES test_cartesian_guard.cpp
  LIBS gap::controller gap_alloc_counter
  LABELS property)
