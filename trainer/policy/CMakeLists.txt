# Policy training (issue 7): the vision-proprioception policy, GAP and the baselines.
# libtorch lives in four TUs (model, trainer, policy, probe); config, loader, ridge and plots are
# torch-free and compile fast.
if(NOT GAP_WITH_TORCH)
  return()
endif()

gap_add_library(trainer_policy
  SOURCES
    src/config.cpp
    src/loader.cpp
    src/plot.cpp
    src/model.cpp
    src/small_matmul.cpp
    src/fused_adam.cpp
    src/trainer.cpp
    src/policy.cpp
    src/ridge.cpp
    src/probe.cpp
  PUBLIC_LIBS gap::trainer_data ${TORCH_LIBRARIES}
  PRIVATE_LIBS gap::plot ${OpenCV_LIBS} nlohmann_json::nlohmann_json)

gap_add_executable(gap-train-policy
  SOURCES apps/gap_train_policy.cpp
  LIBS gap::trainer_policy CLI11::CLI11)

# Linear probe of z_v (docs/policy.md, "Linear probe").
gap_add_executable(gap-train-probe
  SOURCES apps/gap_train_probe.cpp
  LIBS gap::trainer_policy CLI11::CLI11)
