# monitor: health at a glance from a terminal (docs/MONITORING.md). gap::monitor decodes any
# gap lcmtype by fingerprint and keeps per-channel and per-process health; gap-top (dashboard,
# --once --json), gap-echo and gap-hz are thin mains over it; gap-launch's health lines use it.

# The JSON decoders of every lcmtypes/*.lcm type, generated like the C++ headers themselves.
set(gap_monitor_lcm_files "")
foreach(n ${GAP_LCM_TYPE_NAMES})
  list(APPEND gap_monitor_lcm_files ${CMAKE_SOURCE_DIR}/lcmtypes/${n}.lcm)
endforeach()
set(gap_monitor_decoders ${CMAKE_CURRENT_BINARY_DIR}/gap_monitor_decoders.inc)
add_custom_command(
  OUTPUT ${gap_monitor_decoders}
  COMMAND ${CMAKE_COMMAND} "-DLCM_FILES=${gap_monitor_lcm_files}" -DOUT=${gap_monitor_decoders}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/GenDecoders.cmake
  DEPENDS ${gap_monitor_lcm_files} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/GenDecoders.cmake
  COMMENT "gap::monitor: JSON decoders for lcmtypes/*.lcm"
  VERBATIM)

gap_add_library(monitor
  SOURCES src/channel_stats.cpp src/decode.cpp src/bus_monitor.cpp src/tools.cpp ${gap_monitor_decoders}
  PUBLIC_LIBS gap::common gap::lcmtypes nlohmann_json::nlohmann_json
  PRIVATE_LIBS PkgConfig::LCM)
target_include_directories(gap_monitor PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
gap_add_executable(gap-top SOURCES apps/gap_top.cpp LIBS gap::monitor)
gap_add_executable(gap-echo SOURCES apps/gap_echo.cpp LIBS gap::monitor)
gap_add_executable(gap-hz SOURCES apps/gap_hz.cpp LIBS gap::monitor)
