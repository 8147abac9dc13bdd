# The Python path (docs/python.md): the gap_stack package's unittests (label python) and the
# C++ / Python log reader comparison. Python: Debian's /usr/bin/python3 with python3-numpy.
find_program(GAP_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT GAP_PYTHON)
  find_program(GAP_PYTHON NAMES python3)
endif()
if(NOT GAP_PYTHON)
  message(STATUS "no python3: the Python tests are not registered")
  return()
endif()

# Every generated type once, for the C++ side of the comparison (no list to keep in step).
set(gap_type_includes "")
set(gap_type_list "")
foreach(n ${GAP_LCM_TYPE_NAMES})
  string(APPEND gap_type_includes "#include <gap/${n}.hpp>\n")
  string(APPEND gap_type_list " X(gap::${n})")
endforeach()
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/all_lcm_types.hpp
  CONTENT "#pragma once\n${gap_type_includes}#define GAP_FOR_EACH_LCM_TYPE(X)${gap_type_list}\n")

gap_add_test(test_python_log SOURCES test_python_log.cpp
  LIBS gap::trainer_data gap_test_support nlohmann_json::nlohmann_json
  LABELS python TIMEOUT 180)
target_include_directories(test_python_log PRIVATE ${CMAKE_CURRENT_BINARY_DIR} ${CMAKE_SOURCE_DIR}/tests/tools)
target_compile_definitions(test_python_log PRIVATE GAP_PYTHON="${GAP_PYTHON}")
add_dependencies(test_python_log gap_lcmtypes_python gap-record)

# python3 -m unittest over tests/python/test_*.py (they run build/bin/gap-train as a process).
add_test(NAME python_unittest
  COMMAND ${GAP_PYTHON} -m unittest discover -s ${CMAKE_CURRENT_SOURCE_DIR} -p "test_*.py" -v
  WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
set_tests_properties(python_unittest PROPERTIES LABELS python TIMEOUT 900
  ENVIRONMENT "PYTHONPATH=${CMAKE_SOURCE_DIR}/python:${CMAKE_BINARY_DIR}/python;GAP_SOURCE_DIR=${CMAKE_SOURCE_DIR};GAP_BINARY_DIR=${CMAKE_BINARY_DIR};OMP_WAIT_POLICY=PASSIVE")
