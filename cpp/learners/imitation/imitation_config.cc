// ImitationConfig's table, presets and JSON versions.
#include "imitation/imitation_config.h"

#include <stdexcept>

namespace critiq {

const FieldTable<ImitationConfig>& ImitationFields() {
  using Config = ImitationConfig;
  static const FieldTable<ImitationConfig> kFields = {CRITIQ_IMITATION_FIELDS(CRITIQ_FIELD_ENTRY)};
  return kFields;
}

const std::vector<Preset<ImitationConfig>>& ImitationPresets() {
  static const std::vector<Preset<ImitationConfig>> kPresets = {
      {"coin-small", "Coin Search with a 64 x 64 student and 6 iterations (the tests' setting)",
       [](ImitationConfig& c) {
         c.task = "coin";
         c.seed = 0;
         c.hidden = {64, 64};
         c.iterations = 6;
       }},
  };
  return kPresets;
}

void ApplyPreset(const std::string& name, ImitationConfig* c) { ApplyNamedPreset(ImitationPresets(), name, c); }

nlohmann::json ToJson(const ImitationConfig& c) {
  return FieldsToJson(ImitationFields(), c, kImitationConfigVersion);
}

ImitationConfig ImitationConfigFromJson(const nlohmann::json& in) {
  nlohmann::json j = in;
  if (j.is_object() && !j.contains("version")) j["version"] = 2;  // 1: the keys of 2
  if (j.is_object() && j["version"] == 2) {
    j["query_starts"] = 1;  // 2 -> 3: the settings that reproduce those runs
    j["demo_noise"] = 0.0;
    j["version"] = 3;
  }
  if (j.is_object() && j["version"] == 3) {
    j["ema"] = 0.0;  // 3 -> 4: the raw weights act, as in those runs
    j["version"] = 4;
  }
  if (j.is_object() && j["version"] == 4) {
    j["select_top"] = 0;  // 4 -> 5: the best on validation is saved, as in those runs
    j["select_episodes"] = 100;
    j["version"] = 5;
  }
  if (j.is_object() && j["version"] == 5) {
    j["welsch_scale"] = 0.0;  // 5 -> 6: mean squared error, as in those runs
    j["version"] = 6;
  }
  if (j.is_object() && j["version"] == 6) {
    j["label_discount"] = 1.0;  // 6 -> 7: every pair weighs the same, as in those runs
    j["version"] = 7;
  }
  if (j.is_object() && j["version"] == 7) {
    j["label_baseline_steps"] = 0;  // 7 -> 8: no baseline, as in those runs
    j["version"] = 8;
  }
  if (j.is_object() && j["version"] == 8) {
    j["save_states"] = false;  // 8 -> 9: no simulator states written
    j["version"] = 9;
  }
  if (j.is_object() && j["version"] == 9) {
    j["gate"] = "threshold";  // 9 -> 10: our gate with hard labels, as in those runs
    j["gate_window"] = 20;
    j["gate_band"] = 0.15;
    j["gate_run"] = 8;
    j["gate_rollouts"] = 2;
    j["disc_label"] = 1.0;
    j["version"] = 10;
  }
  if (j.is_object() && j["version"] == 10) {
    j["teacher"] = "";  // 10 -> 11: the task's scripted teacher
    j["version"] = 11;
  }
  if (j.is_object() && j["version"] == 11) {
    j["memory"] = "flags";  // 11 -> 12: the flag student
    j["gru_hidden"] = 64;
    j["bptt"] = 0;
    j["seq_batch"] = 8;
    j["version"] = 12;
  }
  if (j.is_object() && j["version"] == 12) {
    j["disc_input"] = "observation";  // 12 -> 13: G on the observation
    j["version"] = kImitationConfigVersion;
  }
  if (j.is_object() && j["version"] != kImitationConfigVersion) {
    throw std::invalid_argument("config: version " + j["version"].dump() + " (this build reads " +
                                std::to_string(kImitationConfigVersion) + " and migrates 1 to " +
                                std::to_string(kImitationConfigVersion - 1) + ")");
  }
  return FieldsFromJson(ImitationFields(), j, "config");
}

ImitationConfig Resolve(ImitationConfig c) {
  // Only -1 means "the recommended": any other value outside a field's range stays, for
  // Validate to refuse by name.
  const bool critiq = c.method == ImitationMethod::kCritiq;
  auto recommend = [](auto& field, auto value) {
    if (field == -1) field = value;
  };
  recommend(c.demo_noise, critiq ? kCritiqDemoNoise : 0.f);
  recommend(c.ema, critiq ? kCritiqEma : 0.f);
  recommend(c.welsch_scale, critiq ? kCritiqWelschScale : 0.f);
  recommend(c.query_starts, critiq ? kCritiqQueryStarts : 1);
  recommend(c.label_discount, critiq ? kCritiqLabelDiscount : 1.f);
  recommend(c.label_baseline_steps, critiq ? kCritiqLabelBaselineSteps : 0);
  return c;
}

void Validate(const ImitationConfig& c) {
  CheckFields(ImitationFields(), c);
  if (c.method == ImitationMethod::kCritiq && c.gate == CritiqGate::kBand && c.query != CritiqQuery::kRollout) {
    throw std::invalid_argument("gate band needs query rollout (the authors' gate rolls the teacher out)");
  }
  if (c.memory == Memory::kGru) {
    if (c.welsch_scale > 0.f) {
      throw std::invalid_argument("memory gru: the sequence loss is the (weighted) squared error (welsch_scale 0)");
    }
    if (c.method == ImitationMethod::kCritiq && (c.gate != CritiqGate::kThreshold || c.query != CritiqQuery::kRollout)) {
      throw std::invalid_argument("memory gru: critiq needs gate threshold and query rollout (the teacher's rollout "
                                  "continues the student's history)");
    }
    if (c.method == ImitationMethod::kCritiq && c.lambda > 0.f) {
      throw std::invalid_argument("memory gru: critiq has no adversarial term for a GRU student yet (give lambda 0)");
    }
  }
  if (c.disc_input == DiscInput::kMemory && (c.memory != Memory::kGru || c.gate != CritiqGate::kThreshold)) {
    throw std::invalid_argument("disc_input memory needs memory gru and gate threshold (G reads the GRU's state)");
  }
  FindTask(c.task).ResolveOptions(c.options);
}

}  // namespace critiq
