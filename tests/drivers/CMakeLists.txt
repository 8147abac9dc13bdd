# Driver tests and the bus emulators (also usable by hand: gap-emu-can, gap-emu-dynamixel).
add_library(gap_drivers_emu STATIC emu/mit_bus_emulator.cpp emu/dynamixel_bus_emulator.cpp)
target_include_directories(gap_drivers_emu PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/emu ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(gap_drivers_emu PUBLIC gap::drivers util)
gap_target_warnings(gap_drivers_emu)

gap_add_executable(gap-emu-can SOURCES emu/gap_emu_can.cpp LIBS gap_drivers_emu CLI11::CLI11)
gap_add_executable(gap-emu-dynamixel SOURCES emu/gap_emu_dynamixel.cpp LIBS gap_drivers_emu CLI11::CLI11)

gap_add_test(test_drivers_protocol SOURCES test_mit_protocol.cpp test_dynamixel_protocol.cpp
  LIBS gap::drivers LABELS drivers TIMEOUT 60)
gap_add_test(test_drivers_can SOURCES test_can_driver.cpp LIBS gap_drivers_emu gap_test_support LABELS drivers TIMEOUT 120)
add_dependencies(test_drivers_can gap-driver-can)
gap_add_test(test_drivers_serial SOURCES test_serial_driver.cpp LIBS gap_drivers_emu gap_test_support LABELS drivers TIMEOUT 120)
add_dependencies(test_drivers_serial gap-driver-serial)
gap_add_test(test_drivers_alloc SOURCES test_alloc.cpp LIBS gap_drivers_emu gap_alloc_counter LABELS drivers TIMEOUT 120)
gap_add_test(test_drivers_node SOURCES test_driver_node.cpp LIBS gap_drivers_emu gap::controller LABELS drivers TIMEOUT 120)
gap_add_test(test_drivers_processes SOURCES test_processes.cpp LIBS gap::common LABELS drivers TIMEOUT 180)
add_dependencies(test_drivers_processes gap-driver-can gap-driver-serial gap-emu-can gap-emu-dynamixel)
