# Catch2 tests, mirroring the components. Each TEST_CASE is one ctest test.
add_library(gap_catch_main STATIC catch_main.cpp)
target_link_libraries(gap_catch_main PUBLIC Catch2::Catch2)

foreach(dir common tools monitor sim_bridge controller drivers teleop camera trainer trainer_policy inference integration study python soak)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
