// config.json of both learners (--config FILE, a checkpoint's config): any text is refused by
// name or gives a config that validates or is refused by name.
#include <stdexcept>

#include "fuzz_util.h"
#include "imitation/imitation_config.h"
#include "rl/retry_config.h"
#include "run/run_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  const std::string path = FuzzInputFile(data, size, "config.json");
  nlohmann::json j;
  try {
    j = ReadJsonFile(path);
  } catch (const std::runtime_error&) {
    return 0;
  }
  try {
    const RetryConfig c = RetryConfigFromJson(j);
    Validate(c);
    ToJson(Resolve(c));
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  try {
    const ImitationConfig c = ImitationConfigFromJson(j);
    Validate(c);
    ToJson(c);
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  return 0;
}
