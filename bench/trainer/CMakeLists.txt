# Trainer benchmarks; each prints one JSON object (run as `gap-bench NAME`).
gap_add_bench(cpd SOURCES bench_cpd.cpp LIBS gap::trainer_data nlohmann_json::nlohmann_json CLI11::CLI11)
target_include_directories(gap-bench-cpd PRIVATE ${CMAKE_SOURCE_DIR}/tests/trainer)  # cpd_trajectories.hpp
if(GAP_WITH_TORCH)
  gap_add_bench(phase_lstm SOURCES bench_phase_lstm.cpp LIBS gap::trainer_ml nlohmann_json::nlohmann_json CLI11::CLI11)
endif()
gap_add_bench(dataset SOURCES bench_dataset.cpp LIBS gap::trainer_data nlohmann_json::nlohmann_json CLI11::CLI11)
