// ReTRy's state loader on its own: LoadState over a RunState built outside RetryRun
// (NewRunState, for Coin Search at the tests' coin-small preset), with any payload. Its sections
// (counters, normaliser, SAC state, replay buffer, generators, lanes, banks, rows, the round in
// progress; a recurrent actor's window store, states and histories) are refused by name or load;
// nothing else may happen. Each input goes into a flag actor's state and a recurrent one's.
// Faster per input than fuzz_resume, which goes through a whole resume.
#include <stdexcept>
#include <string>

#include "rl/retry_checkpoint.h"
#include "rl/retry_config.h"
#include "tasks.h"

namespace {

using namespace critiq;

const RetryConfig& Config(bool gru) {
  static const RetryConfig flags = [] {
    RetryConfig x;
    ApplyNamedPreset(RetryPresets(), "coin-small", &x);
    x.method = RetryMethod::kRetry;
    return Resolve(x);
  }();
  static const RetryConfig recurrent = [] {
    RetryConfig x = flags;
    x.memory = Memory::kGru;
    x.gru_hidden = 16;
    x.seq_buffer = 4000;
    return x;
  }();
  return gru ? recurrent : flags;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  for (const bool gru : {false, true}) {
    const RetryConfig& c = Config(gru);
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
  }
  return 0;
}
