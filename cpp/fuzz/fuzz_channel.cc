// The environment server's commands with any channel content, as a client in another process
// may write it: the input fills the command arrays (mask, seeds, episodes, contexts, seed modes,
// actions, snapshots) of a drawer and a coin server and names the commands to run. Each command
// runs or is refused with a status and a message; nothing else may happen. Snapshots that decode
// go into MuJoCo as they are, so a step from any decodable state is covered too.
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <string>

#include "fuzz_util.h"
#include "serve/env_server.h"

namespace {

using namespace critiq;

EnvServer& Server(int which) {
  static std::unique_ptr<EnvServer> servers[2];
  if (!servers[which]) {
    EnvServerOptions o;
    o.task = which == 0 ? "drawer" : "coin";
    o.num_envs = 2;
    o.file = FuzzDir() + "/channel_" + o.task;
    ::unlink(o.file.c_str());
    servers[which] = std::make_unique<EnvServer>(o);
  }
  return *servers[which];
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 2) return 0;
  EnvServer& s = Server(data[0] & 1);
  const int commands = 1 + (data[1] & 3);
  data += 2;
  size -= 2;
  // The arrays from the file's first one to its end, overwritten by the input from the start.
  unsigned char* base = s.base();
  const EnvChannelLayout l = LayoutOf(s.dims());
  const size_t span = l.file_bytes - l.offset[kMask];
  // Command codes come from the input's last bytes (0..7: the known ones and two unknown).
  for (int k = 0; k < commands; ++k) {
    const size_t n = std::min(size, span);
    std::memcpy(base + l.offset[kMask], data, n);
    const uint32_t code = size > 0 ? data[size - 1 - (k % size)] & 7 : 2;
    s.Execute(static_cast<Command>(code));
    if (code == static_cast<uint32_t>(Command::kClose)) continue;  // Execute does not exit
  }
  return 0;
}
