# gap-bench camera: gap-camera's stream in real time on a file (or synthetic) source.
gap_add_bench(camera SOURCES bench_camera.cpp
  LIBS gap::camera gap_alloc_counter opencv_imgcodecs opencv_videoio nlohmann_json::nlohmann_json CLI11::CLI11)
