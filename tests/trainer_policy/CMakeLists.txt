# Policy training tests (issue 7). One torch TU; tiny networks so that the suite runs in a
# few minutes on 2 cores. The data-parallel case runs gap-train-policy processes.
if(GAP_WITH_TORCH AND TARGET gap::trainer_policy)
  gap_add_test(test_trainer_policy SOURCES test_policy.cpp LIBS gap::trainer_policy TIMEOUT 600)
  target_include_directories(test_trainer_policy PRIVATE ${CMAKE_SOURCE_DIR}/trainer/policy/src)
  add_dependencies(test_trainer_policy gap-train-policy)
  # The GAP ablations of issue 16: rho sources, the update measurements, the linear probe.
  gap_add_test(test_trainer_ablation SOURCES test_ablation.cpp LIBS gap::trainer_policy TIMEOUT 600)
  target_include_directories(test_trainer_ablation PRIVATE ${CMAKE_SOURCE_DIR}/trainer/policy/src)
  gap_add_test(test_trainer_kernels SOURCES test_kernels.cpp LIBS gap::trainer_policy TIMEOUT 300)
  target_include_directories(test_trainer_kernels PRIVATE ${CMAKE_SOURCE_DIR}/trainer/policy/src)
  if(TARGET gap-bench-train)
    gap_add_test(test_bench_train SOURCES test_bench_train.cpp LIBS gap_test_support nlohmann_json::nlohmann_json TIMEOUT 300)
    add_dependencies(test_bench_train gap-bench gap-bench-train gap-train-policy)
  endif()
endif()
