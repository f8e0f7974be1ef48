// ReTRy's checkpoint file: the frame (magic, version, length, checksum) and the config at the
// payload's start. Any bytes are refused by name or give a payload whose config reads.
#include <stdexcept>

#include "fuzz_util.h"
#include "rl/retry_checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  const std::string path = FuzzInputFile(data, size, "checkpoint.bin");
  try {
    const std::string payload = ReadCheckpointPayload(path);
    ConfigFromPayload(payload, path);
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  // The payload alone (what a checksum would otherwise keep the fuzzer from reaching).
  try {
    ConfigFromPayload(std::string(reinterpret_cast<const char*>(data), size), path);
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  return 0;
}
