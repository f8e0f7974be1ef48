// build/retry_train: trains a student by reinforcement learning, plain SAC or ReTRy (SAC with
// resets to teacher recovery states), and writes a run folder (config.json, metrics.csv,
// final.json, policy.bin; checkpoint.bin while it runs). --resume DIR continues a killed run.
// SIGTERM or SIGINT: a checkpoint at the next chunk boundary, then exit status 75.
#include <algorithm>
#include <cstdio>
#include <string>

#include "cli.h"
#include "core/stop_signal.h"
#include "rl/retry.h"
#include "policy/learned_teacher.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Train a student by RL: SAC, or ReTRy (SAC resetting to teacher recovery states).");
  ConfigFlags<RetryConfig> flags(app, RetryFields(), RetryPresets());
  RunOptions run;
  std::string out, resume;
  bool overwrite = false, quiet = false, print_config = false;
  app.add_option("--out", out, "run folder (required for a new run)")->type_name("DIR");
  app.add_option("--resume", resume, "continue the run in this folder from its checkpoint (its settings are used)")->type_name("DIR");
  app.add_flag("--overwrite", overwrite, "replace a previous run's files in --out");
  std::string config_file;
  app.add_option("--config", config_file, "start from this config.json (e.g. a run folder's: reruns it); flags given override it")->type_name("FILE");
  app.add_flag("--print-config", print_config, "print the config.json this run would write, and exit (no run, no --out needed)");
  AddRunFlags(app, &run, &quiet, /*extend=*/true);

  return RunMain(app, argc, argv, [&]() {
    if (flags.list_presets()) return flags.PrintPresets();
    run.progress = !quiet;
    RetryConfig c;
    if (!TakeResume(app, resume, &out, &run)) {
      if (run.extend_rounds > 0) throw std::runtime_error("--extend-rounds needs --resume DIR");
      if (!print_config) RequireRunFlags(app, " (or --resume DIR)");
      const std::optional<RetryConfig> base = ReadConfigFile<RetryConfig>(config_file, RetryConfigFromJson);
      c = Resolve(flags.Build(base ? &*base : nullptr));
      Validate(c);
      if (print_config) return PrintConfig(ToJson(c));
      Validate(run);
      CheckRunTeacherFile(c.teacher, c.task, c.options, c.models_dir);  // before the folder is made
      if (PrepareRunDir(out, ToJson(c), overwrite) && !quiet) {
        std::fprintf(stderr, "'%s' holds this run, stopped before its first checkpoint: starting it over\n", out.c_str());
      }
    }
    InstallStopHandlers();
    const RetryResult r = TrainRetry(c, out, run);
    if (r.stopped && StopRequested()) {
      // Signal 0: the --request-stop-at test hook asked.
      const std::string by = r.stop_signal != 0 ? "by signal " + std::to_string(r.stop_signal) : "(--request-stop-at)";
      std::printf("stopped %s after %lld env steps, checkpoint written; continue with --resume %s\n", by.c_str(),
                  static_cast<long long>(r.env_steps), out.c_str());
      return kStoppedExitCode;
    }
    if (r.stopped) {
      std::printf("stopped after %d checkpoint(s) (--stop-after-checkpoints); continue with --resume %s\n",
                  run.stop_after_checkpoints, out.c_str());
      return 0;
    }
    std::printf("%s %s seed=%llu: test success %.3f return %.2f over %d episodes, exploration %d, "
                "best round %d, %lld env steps (%.0f steps/s), %lld teacher steps -> %s\n",
                r.config.task.c_str(), NameOf(r.config.method), static_cast<unsigned long long>(r.config.seed),
                r.test.success_rate, r.test.mean_return, r.test.episodes, r.test.exploration_level, r.best_round,
                static_cast<long long>(r.env_steps), r.env_steps / std::max(1e-9, r.train_time_s),
                static_cast<long long>(r.teacher_env_steps), out.c_str());
    return 0;
  });
}
