# inference: gap-infer (the 10 Hz policy process) and gap-eval (lockstep evaluation).
#   gap::inference        torch-free: the node (history, staleness, publication), image conversion
#   gap::inference_torch  the checkpoint-backed PolicyBackend / PhaseEstimator, linear probing, modality
#                         reliance (libtorch)
gap_add_library(inference
  SOURCES src/infer_node.cpp src/image_convert.cpp src/eval_report.cpp
  PUBLIC_LIBS gap::common gap::trainer_data
  PRIVATE_LIBS ${OpenCV_LIBS} nlohmann_json::nlohmann_json)

# Evaluation composes the simulator and the servo (still torch-free); --live drives the real
# processes through gap-launch and sim_collect's LiveEpisodes.
gap_add_library(inference_eval
  SOURCES src/evaluator.cpp src/live_eval.cpp
  PUBLIC_LIBS gap::inference gap::sim_bridge gap::sim_collect gap::controller)

# The checkpoint-backed backends need the policy library (trainer/policy).
if(TARGET gap_trainer_policy)
  gap_add_library(inference_torch
    SOURCES src/checkpoint_backend.cpp src/synthetic_checkpoint.cpp src/probe.cpp src/reliance.cpp
    PUBLIC_LIBS gap::inference
    PRIVATE_LIBS gap::trainer_policy nlohmann_json::nlohmann_json)
  gap_add_executable(gap-infer SOURCES apps/gap_infer.cpp LIBS gap::inference_torch)
  gap_add_executable(gap-eval SOURCES apps/gap_eval.cpp
    LIBS gap::inference_eval gap::inference_torch gap::sim_gl_osmesa gap::plot nlohmann_json::nlohmann_json)
endif()
