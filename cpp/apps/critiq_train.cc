// build/critiq_train: trains a student by BC, DAgger or CritiQ and writes a run folder
// (config.json, metrics.csv, final.json, policy.bin).
#include <cstdio>
#include <string>

#include "cli.h"
#include "imitation.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Train a student by imitation: BC, DAgger or CritiQ (critical state query).");
  ConfigFlags<ImitationConfig> flags(app, ImitationFields(), ImitationPresets());
  RunOptions run;
  std::string out;
  bool overwrite = false, quiet = false, print_config = false;
  app.add_option("--out", out, "run folder");
  app.add_flag("--overwrite", overwrite, "replace a previous run's files in --out");
  std::string config_file;
  app.add_option("--config", config_file, "start from this config.json (e.g. a run folder's: reruns it); flags given override it");
  app.add_flag("--print-config", print_config, "print the config.json this run would write, and exit (no run, no --out needed)");
  AddRunFlags(app, &run, &quiet, /*checkpoints=*/false);

  return RunMain(app, argc, argv, [&]() {
    run.progress = !quiet;
    if (!print_config) RequireRunFlags(app, "");
    const std::optional<ImitationConfig> base = ReadConfigFile<ImitationConfig>(config_file, ImitationConfigFromJson);
    const ImitationConfig c = flags.Build(base ? &*base : nullptr);
    Validate(c);
    if (print_config) return PrintConfig(ToJson(c));
    PrepareOutDir(out, {"config.json", "metrics.csv", "final.json", "policy.bin"}, overwrite);
    const ImitationResult r = TrainImitation(c, out, run);
    std::printf("%s %s seed=%llu: test success %.3f over %d episodes, exploration %d, "
                "teacher queries %lld, dataset %lld, best iteration %d -> %s\n",
                c.task.c_str(), NameOf(c.method), static_cast<unsigned long long>(c.seed),
                r.test.success_rate, r.test.episodes, r.test.exploration_level,
                static_cast<long long>(r.teacher_queries), static_cast<long long>(r.dataset_size),
                r.best_iteration, out.c_str());
    return 0;
  });
}
