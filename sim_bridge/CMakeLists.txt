# sim_bridge: gap-sim (MuJoCo 2.2 stand-in for the arm), gap-expert, gap-collect.
# The library links no GL backend: each binary links exactly one of gap::sim_gl_osmesa or
# gap::sim_gl_egl (MuJoCo picks EGL whenever libEGL is loaded, see docs/sim_bridge.md).
gap_add_library(sim_bridge
  SOURCES
    src/tasks.cpp
    src/world.cpp
    src/sim_node.cpp
    src/camera.cpp
    src/expert.cpp
    src/bus_log.cpp
  PUBLIC_LIBS gap::common mujoco::mujoco)
target_compile_definitions(gap_sim_bridge PRIVATE GAP_SIM_MODELS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/models")

gap_add_library(sim_gl_osmesa SOURCES src/gl_osmesa.cpp PUBLIC_LIBS gap::sim_bridge PRIVATE_LIBS PkgConfig::OSMESA)
if(TARGET OpenGL::EGL AND TARGET OpenGL::OpenGL)
  gap_add_library(sim_gl_egl SOURCES src/gl_egl.cpp PUBLIC_LIBS gap::sim_bridge PRIVATE_LIBS OpenGL::EGL OpenGL::OpenGL)
endif()

gap_add_executable(gap-sim SOURCES apps/gap_sim.cpp LIBS gap::sim_gl_osmesa)
if(TARGET gap_sim_gl_egl)
  # The same main rendering through EGL (GPU where there is one; EGL_PLATFORM=surfaceless).
  gap_add_executable(gap-sim-egl SOURCES apps/gap_sim.cpp LIBS gap::sim_gl_egl)
  target_compile_definitions(gap-sim-egl PRIVATE GAP_SIM_GL_EGL=1)
endif()
gap_add_executable(gap-expert SOURCES apps/gap_expert.cpp LIBS gap::sim_bridge)

# Collection composes the controller's ServoNode; a separate library keeps gap::sim_bridge
# free of the controller (the controller's own tests may use the sim).
gap_add_library(sim_collect SOURCES src/collect.cpp src/lockstep.cpp PUBLIC_LIBS gap::sim_bridge gap::controller
  PRIVATE_LIBS nlohmann_json::nlohmann_json)
gap_add_executable(gap-collect SOURCES apps/gap_collect.cpp LIBS gap::sim_collect gap::sim_gl_osmesa)
