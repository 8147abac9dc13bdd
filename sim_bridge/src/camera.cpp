#include "gap/sim_bridge/camera.hpp"

#include <mujoco/mujoco.h>

#include <cstring>

#include "gap/sim_bridge/world.hpp"

namespace gap::sim_bridge {

struct CameraRig::TaskContext {
  const mjModel* model = nullptr;
  mjrContext con{};
  std::vector<int> camera_ids;
  ~TaskContext() { mjr_freeContext(&con); }
};

CameraRig::CameraRig(const CameraConfig& config, const GlContextFactory& factory)
    : config_(config), names_(config.names) {
  if (!factory) throw CameraError("no GL backend linked into this binary");
  if (config.width < 1 || config.height < 1 || config.width > 640 || config.height > 480) {
    throw CameraError("camera size must be within 640 x 480 (the scenes' offscreen buffer)");
  }
  context_ = factory(config.width, config.height);
  context_->make_current();
  pixels_.resize(static_cast<size_t>(3 * config.width * config.height));
}

CameraRig::~CameraRig() {
  if (context_) context_->make_current();
  per_task_.clear();
  if (scene_) mjv_freeScene(scene_.get());
}

void CameraRig::render(SimWorld& world, int index, gap::image_t* frame) {
  render(world.model(), world.data(), world.task_index(), world.task().name, world.time_us(), index, frame);
}

void CameraRig::render(const mjModel* m, mjData* d, int task_index, const std::string& task_name, int64_t utime,
                       int index, gap::image_t* frame) {
  const size_t task = static_cast<size_t>(task_index);
  if (per_task_.size() <= task) per_task_.resize(task + 1);
  if (!scene_) {  // the scenes have no skins, so one mjvScene serves every task's model
    scene_ = std::make_unique<mjvScene>();
    mjv_defaultScene(scene_.get());
    mjv_makeScene(m, scene_.get(), 1000);
  }
  if (!per_task_[task]) {  // first frame of this task: upload its model's assets
    auto tc = std::make_unique<TaskContext>();
    tc->model = m;
    mjr_defaultContext(&tc->con);
    mjr_makeContext(m, &tc->con, mjFONTSCALE_100);
    mjr_setBuffer(mjFB_OFFSCREEN, &tc->con);
    if (tc->con.currentBuffer != mjFB_OFFSCREEN) throw CameraError("offscreen framebuffer not supported");
    for (const auto& n : names_) {
      const int id = mj_name2id(m, mjOBJ_CAMERA, n.c_str());
      if (id < 0) throw CameraError("scene " + task_name + " has no camera '" + n + "'");
      tc->camera_ids.push_back(id);
    }
    per_task_[task] = std::move(tc);
  }
  TaskContext& tc = *per_task_[task];
  mjr_setBuffer(mjFB_OFFSCREEN, &tc.con);
  mjvCamera cam;
  mjv_defaultCamera(&cam);
  cam.type = mjCAMERA_FIXED;
  cam.fixedcamid = tc.camera_ids.at(static_cast<size_t>(index));
  mjvOption opt;
  mjv_defaultOption(&opt);
  // The wrist camera is inside the palm's box; geom group 5 holds invisible task sites.
  mjv_updateScene(m, d, &opt, nullptr, &cam, mjCAT_ALL, scene_.get());
  const mjrRect viewport{0, 0, config_.width, config_.height};
  mjr_render(viewport, scene_.get(), &tc.con);
  mjr_readPixels(pixels_.data(), nullptr, viewport, &tc.con);

  const int w = config_.width, h = config_.height;
  frame->utime = utime;
  frame->camera = names_[static_cast<size_t>(index)];
  frame->width = w;
  frame->height = h;
  frame->row_stride = 3 * w;
  frame->pixel_format = gap::image_t::FORMAT_RGB8;
  frame->size = 3 * w * h;
  frame->data.resize(static_cast<size_t>(frame->size));
  // OpenGL reads bottom-up; image_t rows go top-down.
  for (int r = 0; r < h; ++r) {
    std::memcpy(frame->data.data() + static_cast<size_t>(r) * static_cast<size_t>(3 * w),
                pixels_.data() + static_cast<size_t>(h - 1 - r) * static_cast<size_t>(3 * w),
                static_cast<size_t>(3 * w));
  }
}

}  // namespace gap::sim_bridge
