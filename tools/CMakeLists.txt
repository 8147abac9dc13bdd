# tools: gap-launch (supervise a stack from a launch file), gap-record (lcm-logger wrapper),
# gap-estop (the operator's e-stop) and the lcm-spy launcher script (tools/lcm-spy).
gap_add_library(tools
  SOURCES src/launch_spec.cpp src/supervisor.cpp src/recorder.cpp src/estop.cpp
  PUBLIC_LIBS gap::common
  PRIVATE_LIBS ${GAP_TOML} PkgConfig::LCM gap::monitor)  # gap::monitor: gap-launch's health lines
gap_add_executable(gap-launch SOURCES apps/gap_launch.cpp LIBS gap::tools)
gap_add_executable(gap-record SOURCES apps/gap_record.cpp LIBS gap::tools)
gap_add_executable(gap-estop SOURCES apps/gap_estop.cpp LIBS gap::tools)
# lcm-spy needs the type jar.
add_custom_target(gap_tools_all ALL DEPENDS gap_lcmtypes_jar)
