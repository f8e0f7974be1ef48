// 8-bit RGB images and their PNG files (libpng's simplified API).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace critiq {

struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // (height x width x 3), row 0 is the top
};

// Throws std::runtime_error "cannot write PNG 'path': ..." on failure.
void WritePng(const std::string& path, const RgbImage& image);
// Any PNG, converted to 8-bit RGB. Throws std::runtime_error "cannot read PNG 'path': ...".
RgbImage ReadPng(const std::string& path);

}  // namespace critiq
