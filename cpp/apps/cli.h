// Shared main() plumbing: a config's flags generated from its field table (settings.h), the
// execution flags (RunOptions), and RunMain: CLI11 parse errors and exceptions become one
// "error: ..." line and a non-zero exit; --help exits 0.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdio>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/settings.h"
#include "run/run_io.h"

namespace critiq {

// --help as users read it: each option's names without CLI11's "{false}" on a negated flag.
class HelpFormatter : public CLI::Formatter {
 public:
  HelpFormatter() { column_width(34); }
  std::string make_option_name(const CLI::Option* opt, bool positional) const override {
    if (positional) return CLI::Formatter::make_option_name(opt, positional);
    std::string names;
    for (const std::string& n : opt->get_snames()) names += (names.empty() ? "-" : ",-") + n;
    for (const std::string& n : opt->get_lnames()) names += (names.empty() ? "--" : ",--") + n;
    return names;
  }
  // " INT", " FLOAT", " {a,b}" (IsMember's choices), " TEXT": no validator text, no "...".
  std::string make_option_opts(const CLI::Option* opt) const override {
    if (opt->get_type_size() == 0) return "";
    const std::string full = opt->get_type_name();
    std::string type = full.substr(0, full.find(':'));
    for (size_t at = full.find(':'); at != std::string::npos; at = full.find(':', at + 1)) {
      if (full.compare(at + 1, 1, "{") == 0) type = full.substr(at + 1, full.find('}', at) - at);
    }
    if (type == "UINT") type = "INT";
    return type.empty() ? "" : " " + type;
  }
  std::string make_option_desc(const CLI::Option* opt) const override {
    const std::string d = opt->get_default_str();
    return opt->get_description() + (d.empty() ? "" : " (default " + d + ")");
  }
};

inline int RunMain(CLI::App& app, int argc, char** argv, const std::function<int()>& body) {
  app.formatter(std::make_shared<HelpFormatter>());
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
// the defaults and the presets, so a flag always overrides a preset.
template <typename C>
class ConfigFlags {
 public:
  // `required`: the fields a new run must be given (RequireRunFlags), shown without a default.
  ConfigFlags(CLI::App& app, const FieldTable<C>& fields, const std::vector<Preset<C>>& presets,
              const std::set<std::string>& required = {"task", "method"})
      : fields_(fields), presets_(presets) {
    const C defaults;
    for (const Field<C>& f : fields) {
      std::string help = f.doc;
      if (required.count(f.name)) {
        help += " (required, unless --preset or --config gives it)";
      } else if (f.is_bool) {
        help += std::string(" (default ") + (f.show(defaults) == "on" ? f.flag() : f.negation()) + ")";
      } else if (const std::string shown = f.show(defaults); shown != "\"\"") {
        help += " (default " + shown + ")";
      }
      Slot& slot = slots_.emplace_back();  // deque: stable addresses for CLI11
      slot.option = f.is_bool ? app.add_flag(f.flag() + ",!" + f.negation(), slot.on, help)
                              : app.add_option(f.flag(), slot.text, help)->type_name(f.type_name);
      if (f.spec.hidden) slot.option->group("");
    }
    std::string names;
    for (const auto& p : presets) names += std::string(names.empty() ? "" : "; ") + p.name + ": " + p.doc;
    app.add_flag("--list-presets", list_presets_,
                 "print every preset as JSON (its doc and the settings it changes from the defaults) and exit");
    app.add_option("--preset", presets_given_,
                   "named settings applied before the other flags, several in the order given (" + names + ")")
        ->delimiter(',')->type_name("NAME,...");
  }

  // --list-presets: {"NAME": {"doc": "...", "settings": {"key": value, "group": {...}}}, ...},
  // each preset's settings that differ from the defaults, as config.json writes them. The
  // experiment runner reads its preset facts from here.
  bool list_presets() const { return list_presets_; }
  int PrintPresets() const {
    nlohmann::json all = nlohmann::json::object();
    const C defaults;
    for (const Preset<C>& p : presets_) {
      C c;
      p.apply(c);
      nlohmann::json settings = nlohmann::json::object();
      for (const Field<C>& f : fields_) {
        const nlohmann::json v = f.to_json(c);
        if (v == f.to_json(defaults)) continue;
        if (f.group.empty()) {
          settings[f.name] = v;
        } else {
          settings[f.group][f.name] = v;
        }
      }
      all[p.name] = {{"doc", p.doc}, {"settings", settings}};
    }
    std::printf("%s\n", all.dump(2).c_str());
    return 0;
  }

  // The defaults, or `base` (a --config file's settings), then the preset, then the flags given.
  C Build(const C* base = nullptr) const {
    C c = base ? *base : C();
    for (const std::string& p : presets_given_) ApplyNamedPreset(presets_, p, &c);
    for (size_t i = 0; i < fields_.size(); ++i) {
      const Slot& slot = slots_[i];
      if (slot.option->count() == 0) continue;
      if (fields_[i].is_bool) {
        fields_[i].set_bool(c, slot.on);
      } else {
        fields_[i].parse(c, slot.text, fields_[i].flag());
      }
    }
    return c;
  }

 private:
  struct Slot {
    CLI::Option* option = nullptr;
    std::string text;  // options
    bool on = false;   // flags
  };
  const FieldTable<C>& fields_;
  const std::vector<Preset<C>>& presets_;
  std::deque<Slot> slots_;
  std::vector<std::string> presets_given_;
  bool list_presets_ = false;
};

// --config FILE: a config.json (a run folder's reruns it exactly), its older versions migrated;
// the flags given beside it override its settings. Errors name the file.
template <typename C, typename FromJson>
std::optional<C> ReadConfigFile(const std::string& path, FromJson from_json) {
  if (path.empty()) return std::nullopt;
  try {
    return from_json(ReadJsonFile(path));
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error("'" + path + "': " + e.what());
  }
}

// --print-config: the config.json a run would write (sweep.py compares it with a run folder's).
inline int PrintConfig(const nlohmann::json& j) {
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

// A new run needs --out, and --task and --method unless a --preset or --config names them;
// every missing one is named at once.
inline void RequireRunFlags(const CLI::App& app, const std::string& alternative) {
  const bool given_elsewhere = app.count("--preset") > 0 || app.count("--config") > 0;
  std::vector<std::string> missing;
  for (const char* f : {"--task", "--method", "--out"}) {
    if (app.count(f) == 0 && (std::string(f) == "--out" || !given_elsewhere)) missing.push_back(f);
  }
  if (missing.empty()) return;
  std::string names = missing[0];
  for (size_t i = 1; i < missing.size(); ++i) names += (i + 1 == missing.size() ? " and " : ", ") + missing[i];
  throw std::runtime_error(names + (missing.size() == 1 ? " is" : " are") + " required" + alternative);
}

// The execution flags: --threads, --quiet, the checkpoint's, and with `extend` --extend-rounds.
inline void AddRunFlags(CLI::App& app, RunOptions* run, bool* quiet, bool extend) {
  app.add_option("--threads", run->threads, "worker threads, this one included (results do not depend on it)")
      ->capture_default_str();
  app.add_flag("--quiet", *quiet, "no progress lines");
  app.add_option("--checkpoint-every-s", run->checkpoint_every_s,
                 extend ? "checkpoint at the first round end this long after the last (0: every round, < 0: never)"
                        : "< 0: no checkpoints (else one after every iteration: they are small)")
      ->capture_default_str();
  app.add_flag("--keep-checkpoint", run->keep_checkpoint, "keep checkpoint.bin after the run completes");
  if (extend) {
    app.add_flag("--save-rounds", run->save_rounds,
                 "also write every round's actor, as validated, to rounds/round_NNN.bin (a student policy file "
                 "for evaluate; the results do not change)");
    app.add_option("--extend-rounds", run->extend_rounds,
                   "with --resume: run to this many rounds of the same size (the numbers of a run started with that budget)")
        ->check(CLI::Range(1, 1 << 20));
  }
  app.add_option("--stop-after-checkpoints", run->stop_after_checkpoints, "test hook: stop after writing this many checkpoints")
      ->group("");
  app.add_option("--request-stop-at", run->request_stop_at, "test hook: act as on SIGTERM once this many env steps are done")
      ->group("");
  if (extend) {
    app.add_option("--inject-nan-every", run->inject_nan_every, "test hook: every n-th update gets a NaN reward")->group("");
  }
}

// --resume DIR: the run's folder and settings come from its checkpoint, so only execution flags
// may be given beside it. Returns whether the run resumes.
inline bool TakeResume(const CLI::App& app, const std::string& resume, std::string* out, RunOptions* run) {
  if (resume.empty()) return false;
  const std::set<std::string> allowed = {"--resume", "--extend-rounds", "--threads", "--quiet", "--checkpoint-every-s",
                                         "--keep-checkpoint", "--save-rounds", "--stop-after-checkpoints",
                                         "--request-stop-at", "--help"};
  for (const CLI::Option* o : app.get_options()) {
    // CLI11's get_name() is empty for a hidden option (the test hooks): the long name, then.
    const std::string name = o->get_lnames().empty() ? o->get_name(false, true) : "--" + o->get_lnames().front();
    if (o->count() > 0 && allowed.count(name) == 0) {
      throw std::runtime_error(name + " cannot be combined with --resume (the run's settings come from its checkpoint)");
    }
  }
  *out = resume;
  run->resume = true;  // a missing, truncated or foreign checkpoint fails by name
  return true;
}

}  // namespace critiq
