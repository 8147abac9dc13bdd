#pragma once
/// @file camera.hpp
/// Offscreen cameras of gap-sim: MuJoCo's renderer into an offscreen GL context, read back
/// as rgb8 gap::image_t frames (rows top to bottom).
///
/// The GL context comes from a factory, so that the library itself links no GL backend:
/// MuJoCo picks EGL whenever libEGL is in the process, so each binary links exactly one of
/// gap::sim_gl_osmesa (osmesa_context_factory(), the default) or gap::sim_gl_egl
/// (egl_context_factory(), needs EGL_PLATFORM=surfaceless on headless machines).
///
/// Rendering is not on the allocation-free path: a frame costs ~10 ms in software GL and
/// happens at 10 Hz of sim time.

#include <gap/image_t.hpp>

#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

struct mjvScene_;
struct mjModel_;
struct mjData_;
struct mjrContext_;

namespace gap::sim_bridge {

class SimWorld;

/// Thrown when no GL context can be created or a camera is missing from a scene.
class CameraError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// camera.* configuration keys.
struct CameraConfig {
  bool enabled = true;                                  ///< camera.enabled
  int width = 128;                                      ///< camera.width [px]
  int height = 128;                                     ///< camera.height [px]
  double rate_hz = 10.0;                                ///< camera.rate_hz (sim time)
  std::vector<std::string> names{"wrist", "front"};     ///< camera.names: MJCF camera names
};

/// An offscreen GL context that stays current on the thread that created it.
class GlContext {
 public:
  virtual ~GlContext() = default;
  /// Make the context current on the calling thread. @throws CameraError
  virtual void make_current() = 0;
  /// "osmesa" or "egl".
  virtual const char* backend() const noexcept = 0;
};

/// Creates a context able to render width x height (offscreen; the framebuffer itself is
/// MuJoCo's). @throws CameraError
using GlContextFactory = std::function<std::unique_ptr<GlContext>(int width, int height)>;

/// Defined in gap::sim_gl_osmesa (link it, not gap::sim_gl_egl).
GlContextFactory osmesa_context_factory();
/// Defined in gap::sim_gl_egl (link it, not gap::sim_gl_osmesa).
GlContextFactory egl_context_factory();

/// Renders the configured cameras of the current task of a SimWorld.
class CameraRig {
 public:
  /// @throws CameraError if the context cannot be created or the size exceeds the scenes'
  ///         offscreen buffer (640 x 480).
  CameraRig(const CameraConfig& config, const GlContextFactory& factory);
  ~CameraRig();
  CameraRig(const CameraRig&) = delete;
  CameraRig& operator=(const CameraRig&) = delete;

  /// Number of cameras (config.names.size()).
  int count() const noexcept { return static_cast<int>(names_.size()); }
  const std::string& name(int index) const { return names_.at(static_cast<size_t>(index)); }
  /// Render camera `index` of the world's current task into `frame` (rgb8, top row first;
  /// utime set to the world's time, seq left to the publisher). @throws CameraError when the
  /// scene has no such camera.
  void render(SimWorld& world, int index, gap::image_t* frame);
  /// The same from a model and a data whose kinematics are current (the render thread of
  /// gap-sim's realtime clock renders from its own copy of the state).
  void render(const mjModel_* model, mjData_* data, int task_index, const std::string& task_name, int64_t utime,
              int index, gap::image_t* frame);
  const char* backend() const noexcept { return context_->backend(); }

 private:
  struct TaskContext;
  CameraConfig config_;
  std::vector<std::string> names_;
  std::unique_ptr<GlContext> context_;
  std::unique_ptr<mjvScene_> scene_;
  std::vector<std::unique_ptr<TaskContext>> per_task_;
  std::vector<unsigned char> pixels_;
};

}  // namespace gap::sim_bridge
