// --perturb specs, for every task: refused with one line, or a perturbation that applies.
#include <stdexcept>
#include <string>

#include "perturbation.h"
#include "tasks.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  const std::string spec(reinterpret_cast<const char*>(data), size);
  for (const char* task : {"drawer", "push", "nav", "coin"}) {
    try {
      const Perturbation p = ParsePerturbation(spec, task);
      p.Changed();
    } catch (const std::runtime_error&) {
    }
  }
  return 0;
}
