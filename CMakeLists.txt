cmake_minimum_required(VERSION 3.20)
project(gap_stack VERSION 0.1.0 LANGUAGES C CXX)

# gap-stack: an LCM-based real-time control stack for the GAP method.
# Every executable lands in build/bin; each component is one library.

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(GAP_WITH_TORCH "Build the ML components (trainer, inference) against libtorch" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(GapHelpers)
include(GapDependencies)

enable_testing()

add_subdirectory(lcmtypes)
add_subdirectory(auth)     # gap::auth: MACs of authenticated LCM channels (libsodium), below common; gap-keygen
add_subdirectory(common)
add_subdirectory(sim_bridge)
add_subdirectory(controller)
add_subdirectory(drivers)
add_subdirectory(teleop)   # gap-teleop: keyboard / evdev / leader-arm teleoperation (gap::teleop: common only)
add_subdirectory(camera)   # gap-camera: V4L2 / file / synthetic cameras, OpenCV only
add_subdirectory(trainer)
add_subdirectory(inference)
add_subdirectory(monitor)  # gap-top, gap-echo, gap-hz: health at a glance (gap::monitor: common + lcmtypes)
add_subdirectory(tools)
add_subdirectory(study)   # the study runner: drives the executables above, no torch
add_subdirectory(soak)    # gap-soak: the live stack under seeded chaos, checked from outside (docs/soak.md)
add_subdirectory(tests/support)  # allocation counting, shared by tests and benches
add_subdirectory(bench)
add_subdirectory(tests)
