# camera: gap-camera, V4L2 / file / synthetic cameras -> image_t (docs/camera.md).
# OpenCV and gap::common only: no MuJoCo, no libtorch.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
gap_add_library(camera
  SOURCES
    src/camera_config.cpp
    src/source.cpp
    src/v4l2_source.cpp
    src/camera_stream.cpp
    src/area_resize.cpp
  PUBLIC_LIBS gap::common opencv_core
  PRIVATE_LIBS opencv_imgproc opencv_imgcodecs opencv_videoio)
gap_add_executable(gap-camera SOURCES apps/gap_camera.cpp LIBS gap::camera)
