// PNG files through libpng's simplified API (no setjmp error handling to get wrong).
#include "png_io.h"

#include <png.h>

#include <cstring>
#include <stdexcept>

namespace critiq {

void WritePng(const std::string& path, const RgbImage& image) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != static_cast<size_t>(image.width) * image.height * 3) {
    throw std::runtime_error("cannot write PNG '" + path + "': image buffer does not match " +
                             std::to_string(image.width) + "x" + std::to_string(image.height));
  }
  png_image png;
  std::memset(&png, 0, sizeof(png));
  png.version = PNG_IMAGE_VERSION;
  png.width = image.width;
  png.height = image.height;
  png.format = PNG_FORMAT_RGB;
  png.flags = PNG_IMAGE_FLAG_FAST;  // frames are written every step: speed over size
  if (!png_image_write_to_file(&png, path.c_str(), 0, image.rgb.data(), image.width * 3,
                               nullptr)) {
    const std::string msg = png.message;
    png_image_free(&png);
    throw std::runtime_error("cannot write PNG '" + path + "': " + msg);
  }
}

RgbImage ReadPng(const std::string& path) {
  png_image png;
  std::memset(&png, 0, sizeof(png));
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, path.c_str())) {
    const std::string msg = png.message;
    png_image_free(&png);
    throw std::runtime_error("cannot read PNG '" + path + "': " + msg);
  }
  png.format = PNG_FORMAT_RGB;
  RgbImage image;
  image.width = png.width;
  image.height = png.height;
  image.rgb.resize(PNG_IMAGE_SIZE(png));
  if (!png_image_finish_read(&png, nullptr, image.rgb.data(), 0, nullptr)) {
    const std::string msg = png.message;
    png_image_free(&png);
    throw std::runtime_error("cannot read PNG '" + path + "': " + msg);
  }
  return image;
}

}  // namespace critiq
