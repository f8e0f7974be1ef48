// Resuming from a checkpoint file (ReTRy's or imitation's) whose payload is any bytes: the input
// is a framed file whose magic and version are kept and whose length and checksum are made
// right here, so that mutations reach the state loaders past the frame. The run is refused by
// name, or loads its state and stops at its first chance (the request_stop_at hook), writing a
// checkpoint again. Configs that would allocate beyond a small Coin Search run are skipped (a
// real config may ask for a 10^8-transition buffer; the config fuzzer covers their parsing).
#include <algorithm>
#include <cstring>
#include <stdexcept>

#include "core/stop_signal.h"
#include "fuzz_util.h"
#include "imitation/imitation.h"
#include "io/binary_io.h"
#include "rl/retry.h"
#include "rl/retry_checkpoint.h"

namespace {

using namespace critiq;

bool Small(const std::vector<int>& hidden) {
  return hidden.size() <= 3 && std::all_of(hidden.begin(), hidden.end(), [](int h) { return h <= 256; });
}
bool Small(const RetryConfig& c) {
  return c.task == "coin" && c.buffer <= 100000 && c.bank_size <= 100000 && c.student_states <= 100000 &&
         c.lanes <= 4 && c.chunk <= 200 && c.eval_episodes <= 5 && c.val_episodes <= 5 &&
         c.teacher_rollouts <= 20 && c.batch <= 256 && Small(c.sac.hidden);
}
bool Small(const ImitationConfig& c) {
  return c.task == "coin" && c.rollouts <= 5 && c.train_steps <= 100 && c.bc_steps <= 100 && c.disc_steps <= 100 &&
         c.eval_episodes <= 5 && c.val_episodes <= 5 && c.batch <= 256 && Small(c.hidden) && Small(c.disc_hidden);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  constexpr size_t kHeader = 8 + 4 + 8 + 8;  // binary_io.h: magic, version, length, checksum
  if (size < kHeader) return 0;
  Magic magic;
  uint32_t version;
  std::memcpy(magic, data, 8);
  std::memcpy(&version, data + 8, 4);
  const std::string payload(reinterpret_cast<const char*>(data) + kHeader, size - kHeader);
  const std::string& dir = FuzzDir();
  const std::string path = CheckpointPath(dir);
  RunOptions run;
  run.progress = false;
  run.resume = true;
  run.request_stop_at = 1;
  try {
    WriteFramedFile(path, magic, version, payload);
    if (Small(ConfigFromPayload(ReadCheckpointPayload(path), path))) TrainRetry(RetryConfig(), dir, run);
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  ClearStop();
  try {
    WriteFramedFile(path, magic, version, payload);
    if (Small(ImitationConfigFromPayload(ImitationCheckpointPayload(path), path))) {
      TrainImitation(ImitationConfig(), dir, run);
    }
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  }
  ClearStop();
  return 0;
}
