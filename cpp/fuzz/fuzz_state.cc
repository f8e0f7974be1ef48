// ReTRy's state loader on its own: LoadState over a RunState built outside RetryRun
// (NewRunState, for Coin Search at the tests' coin-small preset), with any payload. Its sections
// (counters, normaliser, SAC state, replay buffer, generators, lanes, banks, rows, the round in
// progress) are refused by name or load; nothing else may happen. Faster per input than
// fuzz_resume, which goes through a whole resume.
#include <stdexcept>
#include <string>

#include "rl/retry_checkpoint.h"
#include "rl/retry_config.h"
#include "tasks.h"

namespace {

using namespace critiq;

const RetryConfig& Config() {
  static const RetryConfig c = [] {
    RetryConfig x;
    ApplyNamedPreset(RetryPresets(), "coin-small", &x);
    x.method = RetryMethod::kRetry;
    return Resolve(x);
  }();
  return c;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const RetryConfig& c = Config();
  EnvOptions eo;
  eo.options = c.options;
  eo.horizon = c.horizon;
  static const std::unique_ptr<Env> probe = MakeEnv(c.task, eo);
  RunState s = NewRunState(c, eo, probe->student_obs_dim(), probe->action_dim(), probe->num_options());
  try {
    LoadState(std::string(reinterpret_cast<const char*>(data), size), "fuzz", &s);
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  return 0;
}
