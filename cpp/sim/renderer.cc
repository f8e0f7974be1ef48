// OSMesa context, MuJoCo scene and render context, one fixed camera.
#include "renderer.h"

#include <GL/osmesa.h>

#include <cstring>
#include <stdexcept>

namespace critiq {

void Renderer::ContextDeleter::operator()(osmesa_context* c) const { OSMesaDestroyContext(c); }

Renderer::Renderer(const mjModel* m, int width, int height, const std::string& camera)
    : m_(m), width_(width), height_(height) {
  constexpr int kMaxSide = 8192;
  if (width < 1 || height < 1 || width > kMaxSide || height > kMaxSide) {
    throw std::runtime_error("render size must be 1.." + std::to_string(kMaxSide) +
                             " on each side, got " + std::to_string(width) + "x" +
                             std::to_string(height));
  }
  InstallMujocoHandlers();
  const int cam = mj_name2id(m, mjOBJ_CAMERA, camera.c_str());
  if (cam < 0) throw std::runtime_error("camera '" + camera + "' not found in model");
  scratch_.reset(mj_makeData(m));
  if (!scratch_) throw std::runtime_error("mj_makeData failed");

  gl_.reset(OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 8, nullptr));
  if (!gl_) {
    throw std::runtime_error("cannot create an OSMesa context (is libosmesa6 installed?)");
  }
  color_buffer_.resize(static_cast<size_t>(width) * height * 4);
  MakeCurrent();

  mjv_defaultScene(&scene_);
  mjr_defaultContext(&context_);
  mjv_defaultCamera(&camera_);
  mjv_defaultOption(&option_);
  mjv_defaultPerturb(&perturb_);
  camera_.type = mjCAMERA_FIXED;
  camera_.fixedcamid = cam;
  mjv_makeScene(m, &scene_, 2000);
  // mjr_makeContext sizes the offscreen buffer from vis.global.offwidth/offheight: a shallow copy
  // of the model carries the requested size (it is read during the call only).
  mjModel sized = *m;
  sized.vis.global.offwidth = width;
  sized.vis.global.offheight = height;
  mjr_makeContext(&sized, &context_, mjFONTSCALE_100);
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  if (context_.currentBuffer != mjFB_OFFSCREEN || context_.offWidth < width ||
      context_.offHeight < height) {
    mjr_freeContext(&context_);
    mjv_freeScene(&scene_);
    throw std::runtime_error("OSMesa context has no " + std::to_string(width) + "x" +
                             std::to_string(height) + " offscreen buffer");
  }
  pixels_.resize(static_cast<size_t>(width) * height * 3);
  image_.width = width;
  image_.height = height;
  image_.rgb.resize(pixels_.size());
}

Renderer::~Renderer() {
  OSMesaMakeCurrent(gl_.get(), color_buffer_.data(), GL_UNSIGNED_BYTE, width_, height_);
  mjr_freeContext(&context_);
  mjv_freeScene(&scene_);
}

void Renderer::MakeCurrent() {
  // Several renderers may coexist (one per task in the tests): each binds its own context.
  if (!OSMesaMakeCurrent(gl_.get(), color_buffer_.data(), GL_UNSIGNED_BYTE, width_, height_)) {
    throw std::runtime_error("OSMesaMakeCurrent failed");
  }
}

const RgbImage& Renderer::Render(const mjData* d) {
  MakeCurrent();
  mj_copyData(scratch_.get(), m_, d);
  // Camera and light poses: a freshly reset state has run mj_kinematics only.
  mj_camlight(m_, scratch_.get());
  mjv_updateScene(m_, scratch_.get(), &option_, &perturb_, &camera_, mjCAT_ALL, &scene_);
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  const mjrRect viewport = {0, 0, width_, height_};
  mjr_render(viewport, &scene_, &context_);
  mjr_readPixels(pixels_.data(), nullptr, viewport, &context_);
  // OpenGL's rows run bottom to top; images run top to bottom.
  const size_t row = static_cast<size_t>(width_) * 3;
  for (int y = 0; y < height_; ++y) {
    std::memcpy(image_.rgb.data() + y * row, pixels_.data() + (height_ - 1 - y) * row, row);
  }
  return image_;
}

}  // namespace critiq
