# Trainer tests: the torch-free ones build fast; test_trainer_ml links libtorch.
gap_add_test(test_trainer_cpd SOURCES test_cpd.cpp LIBS gap::trainer_data)
gap_add_test(test_trainer_dataset SOURCES test_dataset.cpp LIBS gap::trainer_data)
# Pairing by log order: a frame logged after its tick's ARM_STATE belongs to the next tick.
gap_add_test(test_trainer_dataset_pairing SOURCES test_dataset_pairing.cpp LIBS gap::trainer_data gap_test_support)
gap_add_test(test_trainer_labels SOURCES test_labels.cpp LIBS gap::trainer_data ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
if(GAP_WITH_TORCH)
  gap_add_test(test_trainer_ml SOURCES test_phase_ml.cpp LIBS gap::trainer_ml)
endif()
# gap-train's configuration (config/train.toml). The process checks run bin/gap-train, which a
# full build (./run test) has built; no build dependency on it, so that this test builds
# without libtorch's training code (gap-train pulls in gap-train-policy).
gap_add_test(test_trainer_config SOURCES test_config.cpp LIBS gap::trainer_data gap::common gap_test_support)
target_include_directories(test_trainer_config PRIVATE ${CMAKE_SOURCE_DIR}/trainer/apps
                                                       ${CMAKE_SOURCE_DIR}/trainer/policy/include)
if(TARGET gap-train)
  target_compile_definitions(test_trainer_config PRIVATE GAP_HAVE_GAP_TRAIN=1)
endif()
# The float filter's bound verified tile by tile, through the CPD's internal header.
gap_add_test(test_trainer_cpd_bound SOURCES test_cpd_bound.cpp LIBS gap::trainer_data)
target_include_directories(test_trainer_cpd_bound PRIVATE ${CMAKE_SOURCE_DIR}/trainer/src)
