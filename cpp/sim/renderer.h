// Offscreen rendering without a GPU or a display: an OSMesa context (llvmpipe) and MuJoCo's
// renderer draw a model's fixed camera into an RGB image (MUJOCO_2_2.md has the recipe).
#pragma once

#include <mujoco/mujoco.h>

#include <memory>
#include <string>
#include <vector>

#include "mujoco_util.h"
#include "png_io.h"

struct osmesa_context;  // <GL/osmesa.h>'s OSMesaContext; kept out of this header

namespace critiq {

class Renderer {
 public:
  // Throws std::runtime_error on a bad size, a camera `camera` not in the model, or an OSMesa
  // context that cannot be created. `m` must outlive the renderer.
  Renderer(const mjModel* m, int width, int height, const std::string& camera);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Draws the state in `d` (a mjData of the same model; left untouched) and returns the image,
  // valid until the next call.
  const RgbImage& Render(const mjData* d);

  int width() const { return width_; }
  int height() const { return height_; }

 private:
  struct ContextDeleter {
    void operator()(osmesa_context* c) const;
  };

  void MakeCurrent();

  const mjModel* m_;
  int width_, height_;
  std::vector<unsigned char> color_buffer_;  // OSMesa's window buffer (height x width x 4)
  std::unique_ptr<osmesa_context, ContextDeleter> gl_;
  mjvScene scene_;
  mjrContext context_;
  mjvCamera camera_;
  mjvOption option_;
  mjvPerturb perturb_;
  // mjv_updateScene writes into its mjData (warning counters): it gets a copy of the caller's.
  UniqueMjData scratch_;
  std::vector<unsigned char> pixels_;  // mjr_readPixels' rows, bottom first (height x width x 3)
  RgbImage image_;
};

}  // namespace critiq
