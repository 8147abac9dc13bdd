# monitor: health at a glance from a terminal (docs/MONITORING.md). gap::monitor decodes any
# gap lcmtype by fingerprint and keeps per-channel and per-process health; gap-top (dashboard,
# --once --json), gap-echo and gap-hz are thin mains over it; gap-launch's health lines use it.
gap_add_library(monitor
  SOURCES src/channel_stats.cpp src/decode.cpp src/bus_monitor.cpp src/tools.cpp
  PUBLIC_LIBS gap::common gap::lcmtypes nlohmann_json::nlohmann_json
  PRIVATE_LIBS PkgConfig::LCM)
gap_add_executable(gap-top SOURCES apps/gap_top.cpp LIBS gap::monitor)
gap_add_executable(gap-echo SOURCES apps/gap_echo.cpp LIBS gap::monitor)
gap_add_executable(gap-hz SOURCES apps/gap_hz.cpp LIBS gap::monitor)
