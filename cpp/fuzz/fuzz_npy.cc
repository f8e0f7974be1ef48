// .npy matrices (retry_train --bc-dataset): any bytes are refused with one error or read into
// exactly rows x cols floats.
#include <stdexcept>

#include "fuzz_util.h"
#include "npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  const std::string path = FuzzInputFile(data, size, "student_obs.npy");
  try {
    const NpyMatrix m = ReadNpyMatrix(path);
    if (m.data.size() != static_cast<size_t>(m.rows) * static_cast<size_t>(m.cols)) __builtin_trap();
  } catch (const std::runtime_error&) {
  }
  return 0;
}
