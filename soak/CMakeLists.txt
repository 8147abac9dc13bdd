# soak: gap-soak, the live stack under a seeded chaos schedule (docs/soak.md). Links no torch;
# trainer_data only for its damage-tolerant log reader, controller for the servo's chunk timing.
gap_add_library(soak
  SOURCES src/schedule.cpp src/garbage.cpp src/monitor.cpp src/soak.cpp
  PUBLIC_LIBS gap::common gap::lcmtypes nlohmann_json::nlohmann_json
  PRIVATE_LIBS gap::trainer_data gap::controller PkgConfig::LCM)
gap_add_executable(gap-soak SOURCES apps/gap_soak.cpp LIBS gap::soak)
target_compile_definitions(gap-soak PRIVATE GAP_SOAK_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
# What a run starts (gap-launch resolves the stack's commands beside itself).
add_dependencies(gap-soak gap-launch gap-sim gap-servo gap-expert gap-record)
