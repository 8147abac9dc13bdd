gap_add_test(test_inference_node SOURCES test_infer_node.cpp LIBS gap::inference ${OpenCV_LIBS})
gap_add_test(test_inference_report SOURCES test_eval_report.cpp LIBS gap::inference)
gap_add_test(test_inference_eval SOURCES test_evaluator.cpp LIBS gap::inference_eval)
# Training / run-time parity of the observation: a lockstep collection with cameras, its
# dataset, and the same logs replayed through InferNode, compared with the policy loader's
# batches (its sources are torch-free and compiled in, so this needs no libtorch).
if(TARGET gap_sim_collect AND TARGET gap_sim_gl_osmesa)
  gap_add_test(test_inference_parity
    SOURCES test_pairing_parity.cpp ${CMAKE_SOURCE_DIR}/trainer/policy/src/loader.cpp
            ${CMAKE_SOURCE_DIR}/trainer/policy/src/config.cpp
    LIBS gap::inference_eval gap::sim_collect gap::sim_gl_osmesa gap::trainer_data gap_test_support ${OpenCV_LIBS}
         nlohmann_json::nlohmann_json
    TIMEOUT 300)
  target_include_directories(test_inference_parity PRIVATE ${CMAKE_SOURCE_DIR}/trainer/policy/include)
endif()
if(TARGET gap_inference_torch)
  gap_add_test(test_inference_checkpoint SOURCES test_infer_checkpoint.cpp LIBS gap::inference_torch TIMEOUT 600)
  add_dependencies(test_inference_checkpoint gap-infer)
  # infer.frame_cache: cache on and off publish bit-identical chunks (cpu-small and paper).
  gap_add_test(test_inference_frame_cache SOURCES test_frame_cache.cpp
    LIBS gap::inference_torch gap::trainer_policy TIMEOUT 600)
  gap_add_test(test_inference_probe SOURCES test_probe.cpp
    LIBS gap::inference_torch gap::trainer_policy gap_test_support nlohmann_json::nlohmann_json TIMEOUT 600)
  add_dependencies(test_inference_probe gap-eval)
  # gap-eval reliance: camera swaps and state perturbations on tiny trained checkpoints.
  gap_add_test(test_inference_reliance SOURCES test_reliance.cpp
    LIBS gap::inference_torch gap::trainer_policy gap_test_support nlohmann_json::nlohmann_json TIMEOUT 300)
  add_dependencies(test_inference_reliance gap-eval)
  # gap-eval --live with the real processes under gap-launch.
  gap_add_test(test_inference_live SOURCES test_live_eval.cpp
    LIBS gap::inference_eval gap::inference_torch nlohmann_json::nlohmann_json TIMEOUT 900)
  add_dependencies(test_inference_live gap-eval gap-launch gap-sim gap-servo gap-infer)
endif()

# The demo's --quick variant end to end (collect -> dataset -> phases -> train -> evaluate),
# and its table has a row per trained policy.
if(TARGET gap-eval)
  add_test(NAME demo_quick
    COMMAND bash -c "set -e; out=${CMAKE_BINARY_DIR}/test-data/demo-quick; rm -rf $out; BUILD_DIR=${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR}/tools/demo.sh --quick --out $out; for p in vision concat gap; do grep -q \"^| $p |\" $out/eval-id/results.md; grep -q \"^| $p |\" $out/eval-ood/results.md; done; grep -q 'pick_place (ood)' $out/results.md"
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(demo_quick PROPERTIES TIMEOUT 1200 LABELS demo)
endif()

# One lockstep episode loop for collection and evaluation: canonical log digests compared.
gap_add_test(test_lockstep_runner SOURCES test_lockstep_runner.cpp
  LIBS gap::inference_eval gap::sim_collect gap_test_support TIMEOUT 600)
