// RetryConfig's table, presets, JSON versions and the checks between fields.
#include "rl/retry_config.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

namespace critiq {

const FieldTable<RetryConfig>& RetryFields() {
  using Config = RetryConfig;
  static const FieldTable<RetryConfig> kFields = [] {
    FieldTable<RetryConfig> f = {CRITIQ_RETRY_FIELDS(CRITIQ_FIELD_ENTRY)};
    for (auto& s : Nest("sac", &RetryConfig::sac, SacFields())) f.push_back(std::move(s));
    return f;
  }();
  return kFields;
}

namespace {

// The head start (critiq+retry): ReTRy from a CritiQ student, kept near it by a decaying BC term.
void HeadStart(RetryConfig& c) {
  c.sac.hidden = {256, 256, 256};
  c.sac.critic_hidden = {64, 64};
  c.sac.actor_lr = 3e-5f;
  c.sac.init_alpha = 0.01f;
  c.init_log_std = -2.f;
  c.critic_warmup = 20000;
  c.bc_weight = 10.f;
  c.bc_pre_tanh = true;
  c.bc_label_weights = true;
  c.critic_context = true;
  c.bc_decay_updates = 200000;
  c.stop_success = 0.95;
  c.stop_rounds = 3;
}

}  // namespace

const std::vector<Preset<RetryConfig>>& RetryPresets() {
  static const std::vector<Preset<RetryConfig>> kPresets = {
      {"coin-small", "Coin Search on a budget of seconds (the tests' setting)",
       [](RetryConfig& c) {
         c.task = "coin";
         c.n_step = 1;
         c.seed = 1;
         c.steps = 3000;
         c.rounds = 3;
         c.bank_sampling = BankSampling::kUniform;
         c.lanes = 3;
         c.chunk = 20;
         c.warmup = 500;
         c.batch = 32;
         c.buffer = 10000;
         c.sac.hidden = {16, 16};
         c.teacher_episodes = 20;
         c.teacher_rollouts = 10;
         c.bank_size = 300;
         c.student_states = 200;
         c.reset_share = 0.2;
         c.val_episodes = 6;
         c.eval_episodes = 10;
       }},
      {"head-start", "critiq+retry: the actor from a CritiQ student (256 x 256 x 256, critiq_train's "
                     "default; give --init-policy and --bc-dataset) with a small log std and learning "
                     "rate, 64 x 64 critics that see the hidden context, warmed up first, a decaying "
                     "BC term before the tanh on pairs drawn by CritiQ's label weights, a low "
                     "starting temperature, and an end once validation holds 0.95 for 3 rounds "
                     "(nav's head start)",
       HeadStart},
      {"head-start-64", "critiq+retry with a 64 x 64 actor fitted first to CritiQ's data (give "
                        "--bc-dataset, no --init-policy) for 20,000 Adam steps, then head-start's "
                        "critics, BC term and temperature at the usual actor learning rate 3e-4, "
                        "300,000 steps and no early end (drawer's and push's head start)",
       [](RetryConfig& c) {
         HeadStart(c);
         c.sac.hidden = {64, 64};
         c.sac.actor_lr = 3e-4f;
         c.init_bc_steps = 20000;
         c.steps = 300000;
         c.stop_success = 0.0;
       }},
      {"pendulum-sb3", "plain one-step SAC on Pendulum as SB3 and RLtools run it (the speed yardstick)",
       [](RetryConfig& c) {
         c.task = "pendulum";
         c.method = RetryMethod::kSac;
         c.n_step = 1;
         c.rounds = 1;
         c.lanes = 1;
         c.chunk = 1;
         c.updates_per_step = 1.0;
         c.normalize = false;
         c.sac.actor_lr = c.sac.critic_lr = c.sac.alpha_lr = 1e-3f;
         c.val_episodes = 1;
         c.eval_episodes = 1;
       }},
  };
  return kPresets;
}

void ApplyPreset(const std::string& name, RetryConfig* c) { ApplyNamedPreset(RetryPresets(), name, c); }

nlohmann::json ToJson(const RetryConfig& c) { return FieldsToJson(RetryFields(), c, kRetryConfigVersion); }

nlohmann::json MigrateRetryConfig(nlohmann::json j) {
  if (!j.is_object()) throw std::invalid_argument("config: not a JSON object");
  if (!j.contains("version")) {
    // Version 1 held the thread count, and older runs lacked settings added later; they ran
    // with what the code did before those settings existed.
    j.erase("threads");
    if (!j.contains("n_step")) j["n_step"] = 1;
    if (!j.contains("bank_replace")) j["bank_replace"] = "reservoir";
    if (!j.contains("bank_sampling")) j["bank_sampling"] = "uniform";
    if (!j.contains("student_from_initial")) j["student_from_initial"] = false;
    if (j.contains("sac") && j["sac"].is_object() && !j["sac"].contains("q_max")) j["sac"]["q_max"] = nullptr;
    j["version"] = 2;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 2) {
    for (const char* k : {"init_policy", "bc_dataset"}) j[k] = "";
    j["init_log_std"] = -1.0;
    j["critic_warmup"] = 0;
    j["init_bc_steps"] = 0;
    j["init_bc_lr"] = 1e-3;
    j["stop_success"] = 0.0;
    j["stop_rounds"] = 3;
    j["bc_weight"] = 0.0;
    j["bc_decay_updates"] = 0;
    if (j.contains("sac") && j["sac"].is_object()) j["sac"]["critic_hidden"] = nlohmann::json::array();
    j["version"] = 3;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 3) {
    j["critic_context"] = false;
    j["bc_pre_tanh"] = false;  // version 3's BC term compared actions (the default)
    j["version"] = 4;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 4) {
    j["best_ties"] = "return";  // version 4 broke ties by validation return
    j["version"] = 5;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 5) {
    j["bc_label_weights"] = false;  // version 5's BC term drew its pairs uniformly
    j["version"] = 6;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 6) {
    j["burst_prob"] = 0.0;  // version 6 had no random bursts
    j["burst_steps"] = 10;
    j["version"] = 7;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 7) {
    j["bank_dataset"] = "";  // version 7's bank began with the teacher episodes alone
    j["version"] = 8;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 8) {
    j["view"] = "student";  // version 8 trained students, from the scripted teacher,
    j["teacher"] = "";      // from the task's initial states
    j["start_burst_steps"] = 0;
    j["hindsight"] = false;
    j["switch_share"] = 0.0;
    j["version"] = 9;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 9) {
    j["shaping"] = 0.0;  // version 9's teachers learnt from the task's reward alone
    j["version"] = 10;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 10) {
    j["validate_searcher"] = false;  // version 10 validated from the task's initial states alone
    j["version"] = 11;
  }
  if (j["version"].is_number_integer() && j["version"].get<int>() == 11) {
    // Version 11's actors read the flags; the GRU's settings at their defaults.
    j["memory"] = "flags";
    j["gru_hidden"] = 64;
    j["gru_chrono"] = -1;
    j["bptt"] = 16;
    j["burn_in"] = 8;
    j["seq_batch"] = 8;
    j["seq_buffer"] = 300000;
    j["version"] = kRetryConfigVersion;
  }
  if (!j["version"].is_number_integer() || j["version"].get<int>() != kRetryConfigVersion) {
    throw std::invalid_argument("config: version " + j["version"].dump() + " (this build reads " +
                                std::to_string(kRetryConfigVersion) + " and migrates 1 to " +
                                std::to_string(kRetryConfigVersion - 1) + ")");
  }
  return j;
}

RetryConfig RetryConfigFromJson(const nlohmann::json& j) {
  return FieldsFromJson(RetryFields(), MigrateRetryConfig(j), "config");
}

RetryConfig Resolve(RetryConfig c) {
  const TaskSpec& task = FindTask(c.task);
  const bool retry = c.method == RetryMethod::kRetry;
  if (c.steps == 0) c.steps = retry && task.retry_steps > 0 ? task.retry_steps : task.rl_steps;
  if (c.stop_success == -1) c.stop_success = retry ? task.retry_stop_success : 0.0;
  if (c.sac.gamma == 0) c.sac.gamma = task.rl_gamma;
  if (c.rounds == 0) c.rounds = static_cast<int>(std::max<int64_t>(1, c.steps / 20000));
  return c;
}

LaneSettings LaneSettingsOf(const RetryConfig& c) {
  return {c.reset_share,    c.bank_sampling == BankSampling::kByLevel,
          c.zero_velocities, c.state_stride,
          c.student_from_initial, c.burst_prob,
          c.burst_steps,    c.sac.log_std_min,
          c.sac.log_std_max, c.view,
          c.start_burst_steps, c.hindsight,
          c.switch_share,   c.shaping};
}

int64_t UpdatesDue(const RetryConfig& c, int64_t steps) {
  if (steps <= c.warmup) return 0;
  return static_cast<int64_t>(std::floor(static_cast<double>(steps - c.warmup) * c.updates_per_step));
}

void Validate(const RetryConfig& c) {
  CheckFields(RetryFields(), c);
  Validate(c.sac);
  const TaskSpec& task = FindTask(c.task);
  task.ResolveOptions(c.options);
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  if (c.method == RetryMethod::kRetry && !task.has_success) {
    fail("method retry needs successful teacher episodes, and " + c.task + " has no success condition");
  }
  if (c.bc_weight > 0 && c.bc_dataset.empty()) fail("bc_weight needs bc_dataset");
  if (c.init_bc_steps > 0 && c.bc_dataset.empty()) fail("init_bc_steps needs bc_dataset");
  if (c.bc_label_weights && c.bc_dataset.empty()) fail("bc_label_weights needs bc_dataset");
  if (c.method != RetryMethod::kRetry) {
    if (!c.bank_dataset.empty()) fail("bank_dataset needs method retry (SAC has no bank)");
    if (!c.teacher.empty()) fail("teacher needs method retry (SAC has no teacher)");
  }
  if (c.view == View::kTeacher && c.method != RetryMethod::kSac) {
    fail("view teacher trains a teacher, by method sac (ReTRy's teacher would see what its actor sees)");
  }
  if (c.view != View::kTeacher) {
    const std::pair<bool, const char*> teacher_only[] = {
        {c.switch_share > 0, "switch_share starts a teacher's episodes"},
        {c.hindsight, "hindsight relabels the context the actor sees"},
        {c.shaping > 0, "shaping rewards nearing the hidden goal"},
        {c.validate_searcher, "validate_searcher runs the actor as a teacher"}};
    for (const auto& [set, why] : teacher_only) {
      if (set) fail(std::string(why) + ": view teacher only");
    }
  }
  if (c.memory == Memory::kNone) fail("memory none: retry_train's actors have flags or a GRU");
  if (c.memory == Memory::kGru) {
    const std::pair<bool, const char*> flag_only[] = {
        {c.view == View::kTeacher, "view teacher (a teacher sees the context: nothing to remember)"},
        {!c.init_policy.empty(), "init_policy"},
        {!c.bc_dataset.empty(), "bc_dataset (the head start's BC terms)"},
        {!c.bank_dataset.empty(), "bank_dataset (its states have no history to replay)"}};
    for (const auto& [set, what] : flag_only) {
      if (set) fail(std::string("memory gru: not with ") + what);
    }
  }
  if (c.shaping > 0 && !task.has_potential) fail("shaping: " + c.task + " has no potential (push and nav have)");
  if (c.validate_searcher && !task.searches) fail("validate_searcher: " + c.task + " has no options to search");
  if (c.view == View::kTeacher && c.critic_context) {
    fail("critic_context adds nothing to view teacher: the actor sees the context");
  }
  if (c.view == View::kTeacher && (!c.init_policy.empty() || !c.bc_dataset.empty())) {
    fail("init_policy and bc_dataset are a student's: not with view teacher");
  }
  const RetryConfig r = Resolve(c);
  if (r.rounds > r.steps) fail("rounds must be in 1..steps, got " + std::to_string(r.rounds));
  if (UpdatesDue(r, r.steps) == 0) {
    fail("a budget of " + std::to_string(r.steps) + " steps makes no update (the first " + std::to_string(r.warmup) +
         " act at random, then " + settings_detail::ShowNumber(r.updates_per_step) +
         " per step): raise --steps or lower --warmup");
  }
}

}  // namespace critiq
