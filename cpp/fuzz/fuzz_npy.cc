// .npy arrays (retry_train --bc-dataset's float32 pairs, --bank-dataset's float64, int32 and uint8
// states): any bytes are refused with one error or read into exactly rows x cols values, for
// every dtype the loaders read.
#include <stdexcept>

#include "fuzz_util.h"
#include "io/npy.h"

namespace {
template <typename T>
void ReadAs(const std::string& path) {
  try {
    const critiq::NpyArray<T> m = critiq::ReadNpy<T>(path);
    if (m.data.size() != static_cast<size_t>(m.rows) * static_cast<size_t>(m.cols)) __builtin_trap();
  } catch (const std::runtime_error&) {
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = critiq::FuzzInputFile(data, size, "student_obs.npy");
  ReadAs<float>(path);
  ReadAs<double>(path);
  ReadAs<int32_t>(path);
  ReadAs<uint8_t>(path);
  return 0;
}
