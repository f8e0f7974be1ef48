// ReTRy's and SAC's settings, declared once (settings.h): the struct, the flags of retry_train,
// config.json (version 12; versions 1-11 load through MigrateRetryConfig) and validation.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "core/settings.h"
#include "lanes/collector.h"
#include "policy/student.h"
#include "sac/sac.h"
#include "tasks.h"

namespace critiq {

enum class RetryMethod { kSac, kRetry };
CRITIQ_ENUM_NAMES(RetryMethod, {RetryMethod::kSac, "sac"}, {RetryMethod::kRetry, "retry"});
enum class BankReplace { kUniform, kReservoir };
CRITIQ_ENUM_NAMES(BankReplace, {BankReplace::kUniform, "uniform"}, {BankReplace::kReservoir, "reservoir"});
enum class BankSampling { kUniform, kByLevel };
CRITIQ_ENUM_NAMES(BankSampling, {BankSampling::kUniform, "uniform"}, {BankSampling::kByLevel, "by_level"});
enum class BestTies { kReturn, kLatest };
CRITIQ_ENUM_NAMES(BestTies, {BestTies::kReturn, "return"}, {BestTies::kLatest, "latest"});

// type, name, default, doc, range/choices (the struct's members and the flags, in this order).
#define CRITIQ_RETRY_FIELDS(X)                                                                     \
  X(std::string, task, "drawer", "task", OneOf(TaskNames))                                       \
  X(RetryMethod, method, RetryMethod::kRetry,                                                      \
    "sac: episodes start at the task's initial states; retry: also from the teacher's bank", Any()) \
  X(uint64_t, seed, 0, "training seed (networks, episodes, banks)", Any())                        \
  X(int, options, 0, "number of options (0: the task's default)", In(0, 64))                      \
  X(int, horizon, 0, "training episode horizon (0: the task's training horizon)", AtLeast(0))     \
  X(std::string, models_dir, "", "models directory (empty: $CRITIQ_MODELS_DIR, else beside the binary, else the source)", \
    Any().Flag("models"))                                                                         \
  /* Budget and schedule. */                                                                       \
  X(int64_t, steps, 0,                                                                             \
    "student env steps, the RL budget, teacher steps not included (0: the task's recommended "     \
    "budget: 600,000 on drawer and push, 1,000,000 on nav, 2,000,000 for ReTRy on nav)",        \
    AtLeast(0))                                                                                    \
  X(int, rounds, 0,                                                                                \
    "rounds = evaluation periods (validation, metrics row, teacher phase, checkpoint; 0: one per " \
    "20,000 steps)", AtLeast(0))                                                                   \
  X(int, lanes, 2, "environments stepping the student side by side (results depend on it)", In(1, 256)) \
  X(int, chunk, 50, "steps per lane between update phases", AtLeast(1))                           \
  X(int64_t, warmup, 5000, "first env steps act uniformly at random; no updates before", AtLeast(0)) \
  X(double, updates_per_step, 1.0, "gradient steps per env step after warm-up", In(0, 1000))       \
  X(int, batch, 128, "minibatch size", In(1, 1 << 20))                                             \
  X(int, n_step, 5, "n-step returns (1: plain one-step SAC targets, as SB3)", In(1, 100))          \
  X(int64_t, buffer, 1000000, "replay capacity (transitions)", In(1, 1e8))                         \
  X(bool, normalize, true, "fit the observation normaliser on the warm-up data, then fix it", Any()) \
  X(float, norm_min_std, 0.05f, "floor on each fitted observation std", Above(0))                  \
  X(View, view, View::kStudent,                                                                    \
    "the actor's observation: student (the student's view) or teacher (the teacher's, context "   \
    "included: a learned teacher for --teacher; method sac)", Any())                             \
  X(int, start_burst_steps, 0,                                                                     \
    "each episode from the task's initial states starts with uniform random actions, as many as "  \
    "drawn from 0 to this (random starts: the states a student may leave; 0: none)", In(0, 100000)) \
  X(bool, hindsight, false,                                                                        \
    "view teacher: an episode that reaches another option's success also trains as that option's " \
    "episode up to there (hindsight relabelling of the context)", Any())                           \
  X(double, switch_share, 0.0,                                                                     \
    "view teacher: share of episodes that start where an episode just solved an option, with "     \
    "another context (the states a student's wrong choice leaves; 0: none)", In(0, 1))            \
  X(double, shaping, 0.0,                                                                          \
    "view teacher: reward shaping, this many reward units per metre a step brings the state "     \
    "nearer the goal (push: the block to the spot, plus 0.2 x the end effector to the block; nav: " \
    "the base to the room); an episode gains it for the distance it closed (0: none)", In(0, 1e4)) \
  X(bool, critic_context, false,                                                                   \
    "asymmetric critics: they also see the hidden context (one-hot), the actor never does; "      \
    "training only, the saved student acts on its own observation", Any())                        \
  X(Memory, memory, Memory::kFlags,                                                                \
    "what the actor remembers of its episode: flags (the task's tried flags end its observation) " \
    "or gru (no flags: a GRU over the features carries the episode; the critics still read the "  \
    "flags, training only; the actor's updates are on windows of the lanes' steps, and a reset "  \
    "to a bank state replays the features read before it)", Any())                               \
  X(int, gru_hidden, 64, "memory gru: the actor's GRU state size", In(1, 4096))                  \
  X(int, gru_chrono, -1,                                                                           \
    "memory gru: the GRU's update gate starts with timescales up to this many steps (chrono "     \
    "init; -1: the training horizon, 0: torch's init)", AtLeast(-1))                              \
  X(int, bptt, 16, "memory gru: steps of each window the actor's loss counts", In(1, 4096))       \
  X(int, burn_in, 8,                                                                               \
    "memory gru: steps of the episode before each window read without a loss, from the stored "   \
    "state", In(0, 4096))                                                                         \
  X(int, seq_batch, 8, "memory gru: windows per actor update", In(1, 1 << 16))                    \
  X(int64_t, seq_buffer, 300000, "memory gru: the windows' store (steps, over all lanes)", In(1, 1e8)) \
  /* ReTRy. */                                                                                     \
  X(std::string, teacher, "",                                                                      \
    "policy.bin of a learned teacher (retry_train --method sac --view teacher) for the bank, in "  \
    "place of the task's scripted controller (retry only)", Any())                                \
  X(int, teacher_episodes, 200, "initial bank: teacher episodes from the task's initial states", AtLeast(0)) \
  X(int, teacher_rollouts, 300, "per round: teacher rollouts from sampled student states", AtLeast(0)) \
  X(int64_t, bank_size, 50000, "D_teacher capacity (states)", In(1, 1e7))                         \
  X(BankReplace, bank_replace, BankReplace::kUniform,                                              \
    "a full bank replaces a uniformly chosen state (uniform) or keeps a reservoir sample", Any())  \
  X(BankSampling, bank_sampling, BankSampling::kByLevel,                                           \
    "resets and teacher starts draw a level (options tried) uniformly, then a state of it "        \
    "(by_level, recommended), or states uniformly (uniform, the paper's)", Any())                  \
  X(bool, student_from_initial, true,                                                              \
    "D_student only from episodes started at the task's initial states", Any().Negation("student-from-all")) \
  X(int64_t, student_states, 50000, "D_student capacity (then uniform replacement)", In(1, 1e7))  \
  X(int, state_stride, 1, "every k-th state of an episode is offered to the banks", AtLeast(1))   \
  X(double, reset_share, 0.5, "share of student episodes from the task's initial states", In(0, 1)) \
  X(std::string, bank_dataset, "",                                                                \
    "critiq_train's DIR/dataset written with --save-states: its states (teacher rollouts from "   \
    "CritiQ's demonstrations and critical states) join the initial bank after the teacher "       \
    "episodes, in file order (retry only)", Any())                                                 \
  X(bool, zero_velocities, true, "bank resets zero the velocities (as the authors did)", Any())   \
  X(double, burst_prob, 0.0,                                                                       \
    "per student step the actor would act: the chance that a burst of burst-steps uniform random " \
    "actions starts instead (off-course states the policy's own episodes rarely reach; 0: none)", \
    In(0, 1))                                                                                      \
  X(int, burst_steps, 10, "actions per random burst (it ends early with its episode)", In(1, 10000)) \
  /* A head start (method critiq+retry): the actor from a student, then a BC term. */            \
  X(std::string, init_policy, "",                                                                  \
    "policy.bin of a student (critiq_train's or retry_train's) the actor starts from: its action " \
    "as the actor's mean, its normaliser; --hidden must be its hidden sizes; warm-up steps act with it", \
    Any())                                                                                         \
  X(float, init_log_std, -1.0f, "the actor's initial log std with init-policy from critiq_train or init-bc-steps", \
    In(-20, 2))                                                                                    \
  X(int, init_bc_steps, 0,                                                                         \
    "before RL, fit the actor's action to bc-dataset's teacher actions for this many Adam steps "  \
    "(an actor of any size from CritiQ's data; without init-policy the normaliser is fitted on it)", \
    AtLeast(0))                                                                                    \
  X(float, init_bc_lr, 1e-3f, "Adam learning rate of that fit", Above(0))                          \
  X(int64_t, critic_warmup, 0,                                                                     \
    "the first updates train the critics alone (the actor and temperature held)", AtLeast(0))      \
  X(std::string, bc_dataset, "",                                                                   \
    "folder with student_obs.npy and teacher_action.npy (critiq_train's DIR/dataset) for the BC term", \
    Any())                                                                                         \
  X(float, bc_weight, 0.0f,                                                                        \
    "weight of the BC term (bc-pre-tanh says which) on dataset batches, at the first "            \
    "actor update", AtLeast(0))                                                                    \
  X(int64_t, bc_decay_updates, 0,                                                                  \
    "the BC weight falls linearly to 0 over this many actor updates (0: it stays)", AtLeast(0))   \
  X(bool, bc_pre_tanh, false,                                                                      \
    "the BC term (and init-bc-steps' fit) compares the actor's mean with atanh of the teacher's "  \
    "action (clipped to +-0.995), so its gradient holds saturated actions (head-start sets it); "  \
    "else tanh(mean) with the action", Any().Negation("bc-in-action-space"))                       \
  X(bool, bc_label_weights, false,                                                                 \
    "the BC term (and init-bc-steps' fit) draws bc-dataset's pairs in proportion to its "          \
    "label_weight.npy (the weights critiq_train's label weighting gave them; the head-start "    \
    "presets set it), else uniformly", Any().Negation("bc-uniform-pairs"))                                     \
  /* Evaluation. */                                                                                \
  X(int, val_episodes, 30, "validation episodes per round (picks the best round)", AtLeast(1))    \
  X(bool, validate_searcher, false,                                                                \
    "view teacher: validation also runs the actor as the realizable searcher (told the first "     \
    "option not yet tried, so it must go on from wrong ones, as CritiQ's and ReTRy's teacher "    \
    "rollouts from a student's states must); the round's validation success is the lower of the " \
    "two, for the best round and stop-success", Any())                                             \
  X(BestTies, best_ties, BestTies::kReturn,                                                       \
    "among the rounds at the best validation success, the test takes the one with the highest "    \
    "validation return (return) or the latest (latest: the most RL)", Any())                       \
  X(double, stop_success, -1.0,                                                                    \
    "end the run early once validation success has been >= this for stop-rounds rounds in a row " \
    "(0: never; -1: the task's recommended, for ReTRy on drawer, push and nav 0.95, else never; " \
    "the test is of the best round as always)", In(0, 1).OrRecommended())                         \
  X(int, stop_rounds, 3, "rounds in a row at stop-success that end the run", AtLeast(1))         \
  X(int, eval_episodes, 100, "final test episodes", AtLeast(1))                                   \
  X(uint64_t, eval_seed, 12345, "test episodes' seed: the same for every run and method", Any())

struct RetryConfig {
  CRITIQ_RETRY_FIELDS(CRITIQ_DECLARE_FIELD)
  SacConfig sac;  // networks and update settings (config.json: "sac": {...}; flags as they are)
};

constexpr int kRetryConfigVersion = 12;  // 2: settings declared once, threads out of the config;
                                        // 3: the head start (init_policy, bc_*), critic_hidden,
                                        // stop_success; 4: critic_context, bc_pre_tanh;
                                        // 5: best_ties; 6: bc_label_weights; 7: burst_*;
                                        // 8: bank_dataset; 9: view, teacher, start_burst_steps,
                                        // hindsight, switch_share; 10: shaping;
                                        // 11: validate_searcher; 12: memory, gru_hidden,
                                        // gru_chrono, bptt, burn_in, seq_batch, seq_buffer

const FieldTable<RetryConfig>& RetryFields();
const std::vector<Preset<RetryConfig>>& RetryPresets();
// Throws std::invalid_argument naming the preset and the known ones.
void ApplyPreset(const std::string& name, RetryConfig* c);

nlohmann::json ToJson(const RetryConfig& c);
// Versions 1 (no "version" key: written before settings were declared once) to 11 -> the current
// one (the settings added since, at the values that reproduce those runs).
nlohmann::json MigrateRetryConfig(nlohmann::json j);
// Migrates, then reads every setting; throws std::invalid_argument naming what is wrong.
RetryConfig RetryConfigFromJson(const nlohmann::json& j);
// The settings whose 0 (stop_success: -1) means "recommended" made explicit (what config.json
// records): steps, gamma and ReTRy's stop rule from the task's entry (TaskSpec::rl_steps,
// retry_steps, rl_gamma, retry_stop_success), rounds one per 20,000 steps (at least 1).
RetryConfig Resolve(RetryConfig c);
// What the student lanes read of the config (collector.h).
LaneSettings LaneSettingsOf(const RetryConfig& c);

// The updates owed once `steps` student env steps have been collected (none in the warm-up).
int64_t UpdatesDue(const RetryConfig& c, int64_t steps);
// Throws std::invalid_argument naming the bad field (steps and rounds as Resolve makes them).
void Validate(const RetryConfig& c);

}  // namespace critiq
