# camera tests: virtual time (ManualTimebase), memq:// or a private udpm port; no /dev/video.
gap_add_test(test_camera_stream SOURCES test_camera_stream.cpp LIBS gap::camera opencv_imgcodecs opencv_imgproc opencv_videoio)
gap_add_test(test_camera_config SOURCES test_camera_config.cpp LIBS gap::camera gap_test_support)
add_dependencies(test_camera_config gap-camera)
gap_add_test(test_camera_alloc SOURCES test_camera_alloc.cpp LIBS gap::camera gap_alloc_counter opencv_imgcodecs)
gap_add_test(test_camera_process SOURCES test_camera_process.cpp LIBS gap::common gap_test_support)
add_dependencies(test_camera_process gap-camera)
