gap_add_test(test_monitor_stats SOURCES test_monitor_stats.cpp LIBS gap::monitor TIMEOUT 60)
gap_add_test(test_monitor_tools SOURCES test_monitor_tools.cpp LIBS gap::monitor TIMEOUT 120)
add_dependencies(test_monitor_tools gap-top gap-echo gap-hz)
