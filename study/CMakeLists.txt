# study: the study runner (docs/study.md). Drives gap-collect, gap-train and gap-eval as
# child processes; links neither libtorch nor MuJoCo (gap::plot brings OpenCV for the PNG).
gap_add_library(study
  SOURCES
    src/grid.cpp
    src/plan.cpp
    src/runner.cpp
    src/slurm.cpp
    src/stats.cpp
    src/gather.cpp
  PUBLIC_LIBS gap::common
  PRIVATE_LIBS gap::plot nlohmann_json::nlohmann_json ${GAP_TOML})

gap_add_executable(gap-study SOURCES apps/gap_study.cpp LIBS gap::study)
