# sim_bridge tests: deterministic (lockstep, sim time), no wall-clock timing luck.
gap_add_test(test_sim_world SOURCES test_sim_world.cpp LIBS gap::sim_bridge)
gap_add_test(test_sim_node SOURCES test_sim_node.cpp LIBS gap::sim_bridge)
gap_add_test(test_sim_alloc SOURCES test_sim_alloc.cpp LIBS gap::sim_bridge gap_alloc_counter)
gap_add_test(test_sim_success_alloc SOURCES test_sim_success_alloc.cpp LIBS gap::sim_bridge gap_alloc_counter)
if(TARGET gap_sim_collect)
  gap_add_test(test_sim_expert SOURCES test_sim_expert.cpp LIBS gap::sim_collect TIMEOUT 600)
endif()
gap_add_test(test_sim_camera SOURCES test_sim_camera.cpp LIBS gap::sim_gl_osmesa)
