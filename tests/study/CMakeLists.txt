# The study runner: statistics and grid checks (fast), the runner end to end on the real
# executables at the smallest sizes (needs gap-collect, gap-train, gap-train-policy, gap-eval built).
gap_add_test(test_study_stats SOURCES test_stats.cpp LIBS gap::study)
gap_add_test(test_study_grid SOURCES test_grid.cpp LIBS gap::study)
gap_add_test(test_study_gather SOURCES test_gather.cpp LIBS gap::study nlohmann_json::nlohmann_json)
gap_add_test(test_study_runner SOURCES test_runner.cpp LIBS gap::study nlohmann_json::nlohmann_json LABELS study TIMEOUT 600)
add_dependencies(test_study_runner gap-study)
