# The LCM message contract (package gap). Generated at build time, never committed:
#   C++ headers -> build/lcmtypes/gap/*.hpp (target gap::lcmtypes)
#   Java jar    -> build/lcmtypes/gap_lcmtypes.jar (target gap_lcmtypes_jar), for lcm-spy
#   Python      -> build/python/gap/*.py (target gap_lcmtypes_python; docs/python.md), pure
#                  Python (struct only, no lcm module: Debian 12 has no python3-lcm)
file(GLOB GAP_LCM_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.lcm)
set(GEN_DIR ${CMAKE_BINARY_DIR}/lcmtypes)
set(GAP_LCM_HEADERS "")
set(GAP_LCM_JAVA "")
set(GAP_LCM_TYPE_NAMES "")
foreach(f ${GAP_LCM_FILES})
  get_filename_component(n ${f} NAME_WE)
  list(APPEND GAP_LCM_HEADERS ${GEN_DIR}/gap/${n}.hpp)
  list(APPEND GAP_LCM_JAVA ${GEN_DIR}/java/gap/${n}.java)
  list(APPEND GAP_LCM_TYPE_NAMES ${n})
endforeach()
set(GAP_LCM_TYPE_NAMES ${GAP_LCM_TYPE_NAMES} PARENT_SCOPE)

# Generated into a staging folder and copied only where a header changed: lcm-gen rewrites
# every header, and a new constant in one type must not rebuild everything that includes
# another (Ninja's restat then skips the dependents of unchanged headers).
set(GAP_LCM_STAGING_HEADERS "")
foreach(n ${GAP_LCM_TYPE_NAMES})
  list(APPEND GAP_LCM_STAGING_HEADERS ${GEN_DIR}/staging/gap/${n}.hpp)
endforeach()
add_custom_command(
  OUTPUT ${GAP_LCM_HEADERS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}/staging ${GEN_DIR}/gap
  COMMAND ${LCM_GEN} --cpp --cpp-hpath ${GEN_DIR}/staging ${GAP_LCM_FILES}
  COMMAND ${CMAKE_COMMAND} "-DHEADERS=${GAP_LCM_STAGING_HEADERS}" -P ${CMAKE_SOURCE_DIR}/cmake/HardenLcmDecode.cmake
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${GAP_LCM_STAGING_HEADERS} ${GEN_DIR}/gap
  DEPENDS ${GAP_LCM_FILES} ${CMAKE_SOURCE_DIR}/cmake/HardenLcmDecode.cmake
  COMMENT "lcm-gen: C++ headers for ${CMAKE_CURRENT_SOURCE_DIR}"
  VERBATIM)
add_custom_target(gap_lcmtypes_cpp DEPENDS ${GAP_LCM_HEADERS})

add_library(gap_lcmtypes INTERFACE)
add_library(gap::lcmtypes ALIAS gap_lcmtypes)
add_dependencies(gap_lcmtypes gap_lcmtypes_cpp)
# SYSTEM: generated code is not held to our warning flags.
target_include_directories(gap_lcmtypes SYSTEM INTERFACE ${GEN_DIR})
target_link_libraries(gap_lcmtypes INTERFACE PkgConfig::LCM)

add_custom_command(
  OUTPUT ${GAP_LCM_JAVA}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}/java
  COMMAND ${LCM_GEN} --java --jpath ${GEN_DIR}/java ${GAP_LCM_FILES}
  DEPENDS ${GAP_LCM_FILES}
  COMMENT "lcm-gen: Java sources"
  VERBATIM)
set(CMAKE_JAVA_COMPILE_FLAGS -nowarn -source 11 -target 11)
add_jar(gap_lcmtypes_jar
  SOURCES ${GAP_LCM_JAVA}
  INCLUDE_JARS ${LCM_JAR}
  OUTPUT_NAME gap_lcmtypes
  OUTPUT_DIR ${GEN_DIR})
set(GAP_LCMTYPES_JAR ${GEN_DIR}/gap_lcmtypes.jar CACHE INTERNAL "lcm-spy type jar")

# Python: lcm-gen -p, then the same bounds the C++ headers get (python/harden_lcm_python.cmake).
set(GAP_PY_DIR ${CMAKE_BINARY_DIR}/python)
set(GAP_LCM_PY ${GAP_PY_DIR}/gap/__init__.py)
foreach(n ${GAP_LCM_TYPE_NAMES})
  list(APPEND GAP_LCM_PY ${GAP_PY_DIR}/gap/${n}.py)
endforeach()
add_custom_command(
  OUTPUT ${GAP_LCM_PY}
  # lcm-gen only adds to an existing __init__.py: start afresh so a removed type goes too.
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${GAP_PY_DIR}/gap
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GAP_PY_DIR}
  COMMAND ${LCM_GEN} --python --ppath ${GAP_PY_DIR} ${GAP_LCM_FILES}
  COMMAND ${CMAKE_COMMAND} "-DFILES=${GAP_LCM_PY}" -P ${CMAKE_SOURCE_DIR}/python/harden_lcm_python.cmake
  DEPENDS ${GAP_LCM_FILES} ${CMAKE_SOURCE_DIR}/python/harden_lcm_python.cmake
  COMMENT "lcm-gen: Python types"
  VERBATIM)
add_custom_target(gap_lcmtypes_python ALL DEPENDS ${GAP_LCM_PY})
set(GAP_PYTHON_TYPES_DIR ${GAP_PY_DIR} CACHE INTERNAL "generated Python LCM types (package gap)")
