# gap-bench train (issue 7): policy training throughput next to PyTorch Python, and the time
# to train cpu-small GAP on 50 demonstrations. The Python reference is reference_train.py.
if(GAP_WITH_TORCH AND TARGET gap::trainer_policy)
  gap_add_bench(train SOURCES bench_train.cpp LIBS gap::trainer_policy CLI11::CLI11 nlohmann_json::nlohmann_json)
  target_include_directories(gap-bench-train PRIVATE ${CMAKE_SOURCE_DIR}/trainer/policy/src
                                                     ${CMAKE_SOURCE_DIR}/tests/trainer_policy)
  target_compile_definitions(gap-bench-train PRIVATE GAP_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_dependencies(gap-bench-train gap-train-policy)  # the epochs section runs it
endif()
