// Shared main() plumbing: a config's flags generated from its field table (settings.h), the
// execution flags (RunOptions), and RunMain: CLI11 parse errors and exceptions become one
// "error: ..." line and a non-zero exit; --help exits 0.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdio>
#include <deque>
#include <exception>
#include <functional>
#include <string>

#include "run_io.h"
#include "settings.h"

namespace critiq {

inline int RunMain(CLI::App& app, int argc, char** argv, const std::function<int()>& body) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "error: %s (see --help)\n", e.what());
    return 2;
  }
  try {
    return body();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}

// One flag per field of C, plus --preset. Values are kept as given and applied by Build(), after
// the defaults and the preset, so a flag always overrides the preset.
template <typename C>
class ConfigFlags {
 public:
  ConfigFlags(CLI::App& app, const FieldTable<C>& fields, const std::vector<Preset<C>>& presets)
      : fields_(fields), presets_(presets) {
    const C defaults;
    for (const Field<C>& f : fields) {
      std::string help = f.doc;
      if (!f.choices.empty()) help += " {" + f.choices + "}";
      CLI::Option* o;
      if (f.is_bool) {
        bools_.push_back(false);
        o = app.add_flag(f.flag() + ",!" + f.negation(), bools_.back(),
                         help + " (default " + f.show(defaults) + ")");
      } else {
        texts_.emplace_back();
        o = app.add_option(f.flag(), texts_.back(), help + " (default " + f.show(defaults) + ")");
      }
      if (f.spec.hidden) o->group("");
      options_.push_back(o);
    }
    std::string names;
    for (const auto& p : presets) names += std::string(names.empty() ? "" : "; ") + p.name + ": " + p.doc;
    app.add_option("--preset", preset_, "named settings applied before the other flags (" + names + ")");
  }

  C Build() const {
    C c;
    if (!preset_.empty()) ApplyPreset(preset_, &c);
    size_t b = 0, t = 0;
    for (size_t i = 0; i < fields_.size(); ++i) {
      const Field<C>& f = fields_[i];
      const bool given = options_[i]->count() > 0;
      if (f.is_bool) {
        if (given) f.set_bool(c, bools_[b]);
        ++b;
      } else {
        if (given) f.parse(c, texts_[t], f.flag());
        ++t;
      }
    }
    return c;
  }

 private:
  const FieldTable<C>& fields_;
  const std::vector<Preset<C>>& presets_;
  std::deque<std::string> texts_;  // deque: stable addresses for CLI11
  std::deque<bool> bools_;
  std::vector<CLI::Option*> options_;
  std::string preset_;
};

// The execution flags: --threads, --quiet, and with `checkpoints` those of the checkpoint.
inline void AddRunFlags(CLI::App& app, RunOptions* run, bool* quiet, bool checkpoints) {
  app.add_option("--threads", run->threads, "worker threads, this one included (results do not depend on it)")
      ->capture_default_str();
  app.add_flag("--quiet", *quiet, "no progress lines");
  if (!checkpoints) return;
  app.add_option("--checkpoint-every-s", run->checkpoint_every_s,
                 "checkpoint at the first round end this long after the last (0: every round, < 0: never)")
      ->capture_default_str();
  app.add_flag("--keep-checkpoint", run->keep_checkpoint, "keep checkpoint.bin after the run completes");
  app.add_option("--extend-rounds", run->extend_rounds,
                 "with --resume: run to this many rounds of the same size (the numbers of a run started with that budget)")
      ->check(CLI::Range(1, 1 << 20));
  app.add_option("--stop-after-checkpoints", run->stop_after_checkpoints, "test hook: stop after writing this many checkpoints")
      ->group("");
  app.add_option("--inject-nan-every", run->inject_nan_every, "test hook: every n-th update gets a NaN reward")->group("");
}

}  // namespace critiq
