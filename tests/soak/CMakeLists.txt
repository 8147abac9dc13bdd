# gap-soak: its schedule, hostile messages and seq counting, and the 2-minute soak of the live
# stack (the 60-minute run is documented in docs/soak.md).
gap_add_test(test_soak SOURCES test_soak.cpp LIBS gap::soak gap_test_support LABELS soak integration TIMEOUT 420)
add_dependencies(test_soak gap-soak)
gap_add_test(test_soak_rest_check SOURCES test_soak_rest_check.cpp LIBS gap::soak LABELS soak unit)
