add_executable(gap-test-ping lcm_ping.cpp)
target_link_libraries(gap-test-ping PRIVATE gap::lcmtypes)
set_target_properties(gap-test-ping PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

gap_add_test(test_tools_launch SOURCES test_launch.cpp LIBS gap::tools TIMEOUT 120)
# --check of the shipped robot-PC launch files resolves every command they name.
add_dependencies(test_tools_launch gap-launch gap-test-ping gap-emu-can gap-emu-dynamixel gap-driver-can gap-driver-serial
                 gap-camera gap-servo gap-teleop gap-infer)
gap_add_test(test_tools_launch_args SOURCES test_launch_args.cpp LIBS gap::tools TIMEOUT 120)
add_dependencies(test_tools_launch_args gap-launch)
gap_add_test(test_tools_record SOURCES test_record.cpp LIBS gap::tools TIMEOUT 120)
add_dependencies(test_tools_record gap-record gap-test-ping)
gap_add_test(test_tools_lcm_spy SOURCES test_lcm_spy.cpp LIBS gap::common TIMEOUT 120)
add_dependencies(test_tools_lcm_spy gap_lcmtypes_jar)
gap_add_test(test_tools_logplayer_gui SOURCES test_logplayer_gui.cpp LIBS gap::common TIMEOUT 120)
gap_add_test(test_tools_systemd_units SOURCES test_systemd_units.cpp LIBS gap_test_support TIMEOUT 120)
add_dependencies(test_tools_systemd_units gap-launch)
# gap-bench's command line for every benchmark gap_add_bench registered (bench/ is configured
# before tests/): --help exits 0 without running, an unknown flag exits 2.
get_property(gap_bench_names GLOBAL PROPERTY GAP_BENCHES)
list(JOIN gap_bench_names "," gap_bench_list)
gap_add_test(test_tools_bench_cli SOURCES test_bench_cli.cpp LIBS gap_test_support TIMEOUT 120)
target_compile_definitions(test_tools_bench_cli PRIVATE GAP_BENCHES="${gap_bench_list}")
add_dependencies(test_tools_bench_cli gap-bench)
foreach(b ${gap_bench_names})
  add_dependencies(test_tools_bench_cli gap-bench-${b})
endforeach()
# The command-line contract of every gap-* in build/bin (found at test time): --help, an
# unknown option, a bad number, --print-config; docs/DEVELOPING.md "Command-line contract".
gap_add_test(test_tools_cli_contract SOURCES test_cli_contract.cpp LIBS gap::common gap_test_support LABELS tools TIMEOUT 900)
