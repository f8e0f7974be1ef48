// build/env_server: N environments of one task and their scripted teacher for a client in another
// process (Python's critiq_retry.envs), through the shared-memory file serve/env_channel.h
// describes. Prints "ready FILE" on stdout once the file is whole; exits when the client sends
// close, when its parent process is gone, or on SIGTERM/SIGINT; removes the file.
#include <cstdio>

#include "cli.h"
#include "core/stop_signal.h"
#include "serve/env_server.h"
#include "tasks.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Serve a task's environments to another process through a shared-memory file (serve/env_channel.h).");
  EnvServerOptions o;
  app.add_option("--task", o.task, "task")->required()->check(CLI::IsMember(TaskNames()));
  app.add_option("--file", o.file, "the shared-memory file to create, e.g. /dev/shm/NAME (must not exist)")->required();
  app.add_option("--options", o.options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--horizon", o.horizon,
                 "steps before truncation (0: the task's training horizon, -1: its evaluation horizon)")
      ->check(CLI::Range(-1, 100000000))->capture_default_str();
  app.add_option("--num-envs", o.num_envs, "environments")->check(CLI::Range(1, 4096))->capture_default_str();
  app.add_option("--threads", o.threads, "threads stepping them (results do not depend on it)")
      ->check(CLI::Range(1, 256))->capture_default_str();
  app.add_option("--spin-us", o.spin_us, "microseconds to spin on a request before sleeping on its futex")
      ->check(CLI::Range(0, 100000))->capture_default_str();
  app.add_option("--parent-pid", o.parent, "exit once this process is gone (default: the parent process)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--teacher", o.teacher,
                 "the expert: a learned teacher's policy.bin (retry_train --method sac --view teacher; default: "
                 "the task's scripted controller)");
  app.add_option("--models", o.models, "models directory (default: $CRITIQ_MODELS_DIR, else an installed tree's share/critiq_retry/models, else the source tree's)");
  return RunMain(app, argc, argv, [&]() {
    InstallStopHandlers();
    EnvServer server(o);
    std::printf("ready %s\n", o.file.c_str());
    std::fflush(stdout);
    server.Serve();
    return 0;
  });
}
