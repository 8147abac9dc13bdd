#pragma once
// Internal: the V4L2 source's factory (v4l2_source.cpp), used by make_source.
#include <memory>
#include <string>

#include "gap/camera/source.hpp"

namespace gap::camera {

std::unique_ptr<FrameSource> make_v4l2_source(const std::string& device, const CameraConfig& config,
                                              Timebase& timebase);

}  // namespace gap::camera
