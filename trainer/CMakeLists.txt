# trainer: datasets from LCM logs, change point detection, the phase (rho) model, and later
# the policy. Two libraries so that most of it builds and tests without libtorch:
#   gap::trainer_data  torch-free: log reader, dataset format, CPD, rho baselines, scoring,
#                      plots, and the plain-C++ phase model runtime (for gap-infer)
#   gap::trainer_ml    libtorch: training of the phase LSTM (one TU)
# CPD: the DP (cpd.cpp), the direct definitions (cpd_direct.cpp), the kernels' inputs
# (cpd_prefix.cpp), the portable kernels (cpd_kernels.cpp) and the AVX-512 ones. Those need GCC
# on x86-64 (target attributes, __builtin_cpu_supports) and are picked at run time by the CPU;
# other builds get cpd_no_avx512.cpp, the portable kernels only.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(gap_cpd_simd src/cpd_avx512.cpp)
else()
  set(gap_cpd_simd src/cpd_no_avx512.cpp)
endif()
set(gap_cpd_sources src/cpd.cpp src/cpd_direct.cpp src/cpd_prefix.cpp src/cpd_kernels.cpp ${gap_cpd_simd})
gap_add_library(trainer_data
  SOURCES
    ${gap_cpd_sources}
    src/proprio.cpp
    src/lcm_log.cpp
    src/messages.cpp
    src/dataset.cpp
    src/dataset_builder.cpp
    src/synthetic_log.cpp
    src/rho_labels.cpp
    src/phase_model.cpp
    src/phases.cpp
    src/plot.cpp
  PUBLIC_LIBS gap::common gap::lcmtypes
  PRIVATE_LIBS gap::plot ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
# The CPD hot loops: -O3, no errno from sqrt and OpenMP SIMD pragmas (no OpenMP runtime) so
# that they vectorize; IEEE results are unchanged. On every CPD file, as when it was one file.
set_source_files_properties(${gap_cpd_sources} PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-fopenmp-simd")

# Policy training (issue 7) lives in trainer/policy with its own library gap::trainer_policy.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/policy/CMakeLists.txt)
  add_subdirectory(policy)
endif()

if(GAP_WITH_TORCH)
  # One TU with torch (it costs ~20 s and ~1.3 GB to compile); its header is torch-free.
  gap_add_library(trainer_ml
    SOURCES src/phase_lstm.cpp
    PUBLIC_LIBS gap::trainer_data
    PRIVATE_LIBS ${TORCH_LIBRARIES})
endif()

# `gap-train export` (npz, LeRobot-style; docs/python.md): apart for OpenCV's videoio (mp4).
gap_add_library(trainer_export
  SOURCES src/export.cpp
  PUBLIC_LIBS gap::trainer_data
  PRIVATE_LIBS opencv_imgproc opencv_videoio nlohmann_json::nlohmann_json)

if(GAP_WITH_TORCH)
  gap_add_executable(gap-train SOURCES apps/gap_train.cpp
    LIBS gap::trainer_ml gap::trainer_data gap::trainer_export gap::common nlohmann_json::nlohmann_json)
endif()
# `gap-train policy` / `probe` run gap-train-policy / gap-train-probe: build them with gap-train.
if(TARGET gap-train-policy)
  add_dependencies(gap-train gap-train-policy gap-train-probe)
endif()
