// The replay buffer, the n-step ring and the SAC agent's state as a checkpoint holds them, and a
// recurrent actor's: its window store, its agent with a GRU: any
// bytes are refused by name or load into the preallocated arrays.
#include <sstream>
#include <stdexcept>

#include "sac/replay_buffer.h"
#include "sac/sac.h"
#include "sac/sequence_replay.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  static ReplayBuffer buffer(5, 2, 64);
  static NStepRing ring(3, 5, 2, 0.99f);
  static SequenceReplay seqs(5, 3, 2, 2, 32);
  auto make_agent = [](ActorMemory memory) {
    SacConfig c;
    c.hidden = {8, 8};
    c.gamma = 0.99f;
    Rng rng(1);
    return SacAgent(5, 2, c, rng, 0, memory);
  };
  static SacAgent agent = make_agent({});
  static SacAgent recurrent = make_agent({4, 3});
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  for (int which = 0; which < 5; ++which) {
    std::istringstream in(bytes);
    try {
      if (which == 0) buffer.LoadFrom(in, "fuzz");
      if (which == 1) ring.LoadFrom(in, "fuzz");
      if (which == 2) agent.LoadFrom(in, "fuzz");
      if (which == 3) seqs.LoadFrom(in, "fuzz");
      if (which == 4) recurrent.LoadFrom(in, "fuzz");
    } catch (const std::runtime_error&) {
    }
  }
  return 0;
}
