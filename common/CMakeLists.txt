# common: what several components need. No libtorch, no MuJoCo here.
gap_add_library(common
  SOURCES
    src/app.cpp
    src/atomic_file.cpp
    src/child_process.cpp
    src/clock.cpp
    src/config.cpp
    src/dynamics.cpp
    src/episode.cpp
    src/kinematics.cpp
    src/lcm_node.cpp
    src/log.cpp
    src/realtime.cpp
    src/robot_model.cpp
    src/stats.cpp
  PUBLIC_LIBS gap::lcmtypes gap::auth Eigen3::Eigen CLI11::CLI11 Threads::Threads
  PRIVATE_LIBS ${GAP_TOML} PkgConfig::URDFDOM)
target_compile_definitions(gap_common PRIVATE GAP_SOURCE_DIR_FOR_ROBOTS="${CMAKE_SOURCE_DIR}")

# gap::plot: PNG figures (plot.hpp). Its own library so that OpenCV stays out of gap::common,
# which the real-time components link.
gap_add_library(plot SOURCES src/plot.cpp PUBLIC_LIBS PRIVATE_LIBS ${OpenCV_LIBS})
