// EGL offscreen context (GPU if one is present, else Mesa's software driver). Headless
// machines need EGL_PLATFORM=surfaceless in the environment.
#include <EGL/egl.h>

#include "gap/sim_bridge/camera.hpp"

namespace gap::sim_bridge {
namespace {

class EglContext final : public GlContext {
 public:
  EglContext(int /*width*/, int /*height*/) {
    display_ = eglGetDisplay(EGL_DEFAULT_DISPLAY);
    if (display_ == EGL_NO_DISPLAY) throw CameraError("eglGetDisplay failed (set EGL_PLATFORM=surfaceless?)");
    EGLint major = 0, minor = 0;
    if (!eglInitialize(display_, &major, &minor)) {
      throw CameraError("eglInitialize failed (set EGL_PLATFORM=surfaceless?)");
    }
    const EGLint config_attribs[] = {EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8, EGL_ALPHA_SIZE, 8,
                                     EGL_DEPTH_SIZE, 24, EGL_STENCIL_SIZE, 8, EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT,
                                     EGL_SURFACE_TYPE, EGL_PBUFFER_BIT,
                                     EGL_NONE};
    EGLConfig config = nullptr;
    EGLint count = 0;
    if (!eglChooseConfig(display_, config_attribs, &config, 1, &count) || count < 1) {
      eglTerminate(display_);
      throw CameraError("eglChooseConfig found no OpenGL config");
    }
    if (!eglBindAPI(EGL_OPENGL_API)) {
      eglTerminate(display_);
      throw CameraError("eglBindAPI(EGL_OPENGL_API) failed");
    }
    context_ = eglCreateContext(display_, config, EGL_NO_CONTEXT, nullptr);
    if (context_ == EGL_NO_CONTEXT) {
      eglTerminate(display_);
      throw CameraError("eglCreateContext failed");
    }
    make_current();
  }
  ~EglContext() override {
    eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(display_, context_);
    eglTerminate(display_);
  }
  void make_current() override {
    // Surfaceless: MuJoCo renders into its own framebuffer object.
    if (!eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_)) {
      throw CameraError("eglMakeCurrent failed");
    }
  }
  const char* backend() const noexcept override { return "egl"; }

 private:
  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
};

}  // namespace

GlContextFactory egl_context_factory() {
  return [](int width, int height) -> std::unique_ptr<GlContext> {
    return std::make_unique<EglContext>(width, height);
  };
}

}  // namespace gap::sim_bridge
