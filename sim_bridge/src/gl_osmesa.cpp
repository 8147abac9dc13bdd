// OSMesa offscreen context (software rendering; the default backend of gap-sim).
#include <GL/osmesa.h>

#include <vector>

#include "gap/sim_bridge/camera.hpp"

namespace gap::sim_bridge {
namespace {

class OsmesaContext final : public GlContext {
 public:
  OsmesaContext(int width, int height) : width_(width), height_(height) {
    context_ = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 8, nullptr);
    if (context_ == nullptr) throw CameraError("OSMesaCreateContextExt failed");
    // The default framebuffer is unused (MuJoCo renders into its own offscreen FBO) but
    // OSMesa needs one to make the context current.
    buffer_.resize(static_cast<size_t>(4 * width_ * height_));
    make_current();
  }
  ~OsmesaContext() override { OSMesaDestroyContext(context_); }
  void make_current() override {
    if (!OSMesaMakeCurrent(context_, buffer_.data(), GL_UNSIGNED_BYTE, width_, height_)) {
      throw CameraError("OSMesaMakeCurrent failed");
    }
  }
  const char* backend() const noexcept override { return "osmesa"; }

 private:
  int width_, height_;
  OSMesaContext context_ = nullptr;
  std::vector<unsigned char> buffer_;
};

}  // namespace

GlContextFactory osmesa_context_factory() {
  return [](int width, int height) -> std::unique_ptr<GlContext> {
    return std::make_unique<OsmesaContext>(width, height);
  };
}

}  // namespace gap::sim_bridge
