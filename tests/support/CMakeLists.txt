# gap_alloc_counter: replacement allocation functions that count per thread, for the tests
# and benchmarks that prove a real-time path allocates nothing (alloc_counter.hpp). An
# object library, so the replacements land in the executable itself.
add_library(gap_alloc_counter OBJECT alloc_counter.cpp)
target_include_directories(gap_alloc_counter PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
gap_target_warnings(gap_alloc_counter)

# gap_test_support: header-only helpers shared by the tests (run_process.hpp).
add_library(gap_test_support INTERFACE)
target_include_directories(gap_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

# gap-log-digest: canonical digests of LCM logs (log_digest.hpp), for checking that a change
# to a lockstep path leaves its logs as they were.
gap_add_executable(gap-log-digest SOURCES log_digest_main.cpp LIBS gap_test_support gap::lcmtypes)
