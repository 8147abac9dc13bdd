# gap-bench NAME: a dispatcher that runs build/bin/gap-bench-NAME. Each benchmark prints one
# JSON object on stdout. Each component keeps its benchmarks in bench/<component>/ and
# registers them with gap_add_bench(NAME ...).
gap_add_executable(gap-bench SOURCES gap_bench_main.cpp LIBS gap::common nlohmann_json::nlohmann_json)

foreach(dir sim_bridge controller drivers camera trainer trainer_policy inference common)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
