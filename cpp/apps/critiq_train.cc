// build/critiq_train: trains a student by BC, DAgger or CritiQ and writes a run folder
// (config.json, metrics.csv, final.json, policy.bin, dataset/; checkpoint.bin while it runs).
// --resume DIR continues a killed or stopped run. SIGTERM or SIGINT: the run stops at once, back
// to its last iteration's checkpoint, and exits with status 75.
#include <cstdio>
#include <string>

#include "cli.h"
#include "core/stop_signal.h"
#include "imitation/imitation.h"
#include "policy/learned_teacher.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Train a student by imitation: BC, DAgger or CritiQ (critical state query).");
  ConfigFlags<ImitationConfig> flags(app, ImitationFields(), ImitationPresets());
  RunOptions run;
  std::string out, resume;
  bool overwrite = false, quiet = false, print_config = false;
  app.add_option("--out", out, "run folder (required for a new run)")->type_name("DIR");
  app.add_option("--resume", resume, "continue the run in this folder from its checkpoint (its settings are used)")->type_name("DIR");
  app.add_flag("--overwrite", overwrite, "replace a previous run's files in --out");
  std::string config_file;
  app.add_option("--config", config_file, "start from this config.json (e.g. a run folder's: reruns it); flags given override it")->type_name("FILE");
  app.add_flag("--print-config", print_config, "print the config.json this run would write, and exit (no run, no --out needed)");
  AddRunFlags(app, &run, &quiet, /*extend=*/false);

  return RunMain(app, argc, argv, [&]() {
    if (flags.list_presets()) return flags.PrintPresets();
    run.progress = !quiet;
    ImitationConfig c;
    if (!TakeResume(app, resume, &out, &run)) {
      if (!print_config) RequireRunFlags(app, " (or --resume DIR)");
      const std::optional<ImitationConfig> base = ReadConfigFile<ImitationConfig>(config_file, ImitationConfigFromJson);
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
    const ImitationResult r = TrainImitation(c, out, run);
    if (r.stopped) {
      const bool by_signal = StopRequested();
      if (r.checkpointed) {
        std::printf("stopped%s after iteration %d, checkpoint written; continue with --resume %s\n",
                    by_signal ? (" by signal " + std::to_string(r.stop_signal)).c_str() : " (--stop-after-checkpoints)",
                    r.rows.empty() ? 0 : r.rows.back().iteration, out.c_str());
      } else {
        std::printf("stopped by signal %d before the first checkpoint; rerun from the start\n", r.stop_signal);
      }
      return by_signal ? kStoppedExitCode : 0;
    }
    const ImitationConfig& rc = r.config;
    std::printf("%s %s seed=%llu: test success %.3f over %d episodes, exploration %d, "
                "teacher queries %lld, dataset %lld, best iteration %d -> %s\n",
                rc.task.c_str(), NameOf(rc.method), static_cast<unsigned long long>(rc.seed),
                r.test.success_rate, r.test.episodes, r.test.exploration_level,
                static_cast<long long>(r.teacher_queries), static_cast<long long>(r.dataset_size),
                r.best_iteration, out.c_str());
    return 0;
  });
}
