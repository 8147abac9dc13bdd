# controller benchmarks: gap-bench servo (one JSON object). Tracking needs gap-sim.
if(TARGET gap_sim_bridge)
  gap_add_bench(servo SOURCES bench_servo.cpp LIBS gap::controller gap::sim_bridge nlohmann_json::nlohmann_json gap_alloc_counter)
endif()
