// BC's, DAgger's and CritiQ's settings, declared once (settings.h): the struct, the flags of
// critiq_train, config.json (version 13; versions 1 to 12 migrate) and validation.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/settings.h"
#include "nn/mlp.h"
#include "policy/student.h"
#include "tasks.h"

namespace critiq {

enum class ImitationMethod { kBc, kDagger, kCritiq };
CRITIQ_ENUM_NAMES(ImitationMethod, {ImitationMethod::kBc, "bc"}, {ImitationMethod::kDagger, "dagger"},
                  {ImitationMethod::kCritiq, "critiq"});
enum class CritiqQuery { kState, kRollout };
CRITIQ_ENUM_NAMES(CritiqQuery, {CritiqQuery::kState, "state"}, {CritiqQuery::kRollout, "rollout"});
// CritiQ's critical-state test: ours (the paper's Algorithm 1), or the authors' released one
// (docs/experiments/2026-12-22-the-authors-critiq-code.md).
enum class CritiqGate { kThreshold, kBand };
CRITIQ_ENUM_NAMES(CritiqGate, {CritiqGate::kThreshold, "threshold"}, {CritiqGate::kBand, "band"});
// What G sees beside the action: the student's observation, or (memory gru) the observation and
// the acting student's GRU state after reading it.
enum class DiscInput { kObservation, kMemory };
CRITIQ_ENUM_NAMES(DiscInput, {DiscInput::kObservation, "observation"}, {DiscInput::kMemory, "memory"});

// type, name, default, doc, range/choices (the struct's members and the flags, in this order).
#define CRITIQ_IMITATION_FIELDS(X)                                                                 \
  X(std::string, task, "drawer", "task", OneOf(SearchTaskNames))                                 \
  X(ImitationMethod, method, ImitationMethod::kCritiq, "bc, dagger or critiq", Any())              \
  X(uint64_t, seed, 0, "training seed (demonstrations, rollouts, initialisation)", Any())         \
  X(int, options, 0, "number of options (0: the task's default)", In(0, 64))                      \
  X(std::string, models_dir, "", "models directory (empty: $CRITIQ_MODELS_DIR, else beside the binary, else the source)", \
    Any().Flag("models"))                                                                         \
  /* Data. */                                                                                      \
  X(std::string, teacher, "",                                                                      \
    "policy.bin of a learned teacher (retry_train --method sac --view teacher) for the "           \
    "demonstrations and queries, in place of the task's scripted controller", Any())               \
  X(int, demos, 30, "teacher demonstrations for BC (the start of every method)", AtLeast(1))      \
  X(int, iterations, 10, "DAgger / CritiQ iterations after BC", AtLeast(0))                       \
  X(int, rollouts, 20, "student episodes per iteration", AtLeast(1))                              \
  X(int, horizon, 0, "steps per demonstration and rollout (0: the task's evaluation horizon)", AtLeast(0)) \
  X(double, beta, 0.0, "DAgger: chance of executing the teacher's action per step", In(0, 1))    \
  /* CritiQ. */                                                                                    \
  X(CritiqGate, gate, CritiqGate::kThreshold,                                                      \
    "threshold: a state is critical when G(s, pi(s)) < kappa (Algorithm 1); band: the authors' "   \
    "released test: G sees a window of the last gate_window (observation, action) pairs, a window " \
    "is flagged when G leaves 0.5 +- gate_band, and a state is critical after gate_run flagged "   \
    "windows in a row, the first such in each student episode; G learns the data's windows with "  \
    "the teacher's actions against the same windows with the student's, and the teacher rolls out " \
    "gate_rollouts times per critical state from critical states drawn at random, keeping the "   \
    "successful rollouts (needs query rollout; no adversarial term, as theirs adds no gradient)",  \
    Any())                                                                                         \
  X(int, gate_window, 20, "band: the (observation, action) pairs G sees", In(1, 1000))           \
  X(float, gate_band, 0.15f, "band: a window is flagged when |G - 0.5| > gate_band", InOpen(0, 0.5)) \
  X(int, gate_run, 8, "band: flagged windows in a row that make a state critical", In(1, 100000)) \
  X(int, gate_rollouts, 2, "band: successful teacher rollouts per critical state (each drawn at random)", \
    In(1, 1000))                                                                                   \
  X(float, kappa, 0.3f, "threshold: a state is critical when G(s, pi(s)) < kappa", InOpen(0, 1)) \
  X(float, lambda, 0.1f, "weight of -E_student[G(s, pi(s))] in the student's loss", AtLeast(0))  \
  X(CritiqQuery, query, CritiqQuery::kRollout,                                                     \
    "state: label critical states (Algorithm 1); rollout: the teacher's rollout from one (appendix)", Any()) \
  X(float, support_radius, 0.5f,                                                                   \
    "rollout: the next state leaves the data beyond this normalised distance", AtLeast(0))        \
  X(int, query_starts, -1,                                                                         \
    "rollout: teacher rollouts per student episode, from the first and the last critical states " \
    "that leave the data and evenly between (1: the first, the appendix's; -1: the recommended, " \
    "3 for critiq, and 1, unused, for bc and dagger)", In(1, 64).OrRecommended())                  \
  X(float, demo_noise, -1.f,                                                                       \
    "DART: std of Gaussian noise on the teacher's executed action in demonstrations and queried "  \
    "rollouts, its label kept clean (-1: the method's recommended, 0.2 for critiq and 0 for bc "   \
    "and dagger, the paper's baselines)", In(0, 2).OrRecommended())                                \
  /* Student network and training. */                                                              \
  X(std::vector<int>, hidden, (std::vector<int>{256, 256, 256}),                                   \
    "student hidden sizes (the authors' BC network: 3 x 256, tanh out)", In(1, 65536))            \
  X(Activation, activation, Activation::kRelu, "student hidden activation", Any())               \
  X(Memory, memory, Memory::kFlags,                                                                \
    "what the student remembers of its episode: flags (the task's tried flags end its "           \
    "observation), gru (no flags: a GRU over the features, its state read by the hidden layers, "  \
    "trained on sequences; critiq: with lambda 0, its teacher rollouts continue the student's "    \
    "episode), none (no flags and no memory: the control)", Any())                                 \
  X(int, gru_hidden, 64, "memory gru: the GRU's state size", In(1, 4096))                        \
  X(int, bptt, 0,                                                                                  \
    "memory gru: gradients flow back through windows of this many steps, the state carried on "   \
    "from window to window (0: the whole sequence)", AtLeast(0))                                   \
  X(int, seq_batch, 8, "memory gru: sequences (whole, from their first step) per gradient step",  \
    In(1, 4096))                                                                                   \
  X(float, lr, 1e-3f, "student Adam learning rate", Above(0))                                     \
  X(float, welsch_scale, -1.f,                                                                     \
    "scale s of the student's Welsch loss s^2 (1 - exp(-|a - a_label|^2 / s^2)) per pair: where "   \
    "the labels of one observation conflict it fits one of them, not their mean; the initial BC "  \
    "fit stays the mean squared error (0: mean squared error; -1: the method's recommended, 0 for " \
    "every method)", In(0, 100).OrRecommended())                                                   \
  X(float, label_discount, -1.f,                                                                   \
    "after the initial BC fit, each pair of a teacher rollout (demonstrations, CritiQ's rollout "  \
    "queries) weighs this^(the teacher's steps from it to the rollout's end): where the labels of " \
    "one observation conflict, those that end the episode sooner count more (1: every pair the "   \
    "same; -1: the method's recommended, 0.9 for critiq and 1 for bc and "                         \
    "dagger)", In(0.5, 1).OrRecommended())                                                         \
  X(int, label_baseline_steps, -1,                                                                 \
    "with label_discount < 1, each pair weighs label_discount^(its steps to go - the mean steps "  \
    "to go at its observation), at most 20 (advantage-weighted regression), the mean from a "      \
    "64 x 64 regression net fitted to the data for this many steps each iteration: the weights "   \
    "then act between the conflicting labels of one observation, not between early and late "      \
    "observations (0: no baseline, discount^(steps to go); -1: the method's recommended, 1000 "   \
    "for critiq and 0 for bc and dagger)", In(0, 1000000).OrRecommended())                         \
  X(int, batch, 256, "minibatch size", AtLeast(1))                                                \
  X(int, bc_steps, 3000, "gradient steps of the initial BC fit", AtLeast(0))                      \
  X(int, train_steps, 1000, "gradient steps after each iteration's aggregation", AtLeast(0))      \
  X(bool, retrain, false, "re-initialise the student each iteration (else continue)", Any())     \
  X(bool, save_states, false,                                                                     \
    "also write dataset/state_*.npy: the simulator state at every pair of a successful teacher "   \
    "rollout (demonstrations, rollout queries), for retry_train --bank-dataset; the numbers do "  \
    "not change", Any())                                                                           \
  X(float, ema, -1.f,                                                                              \
    "decay per gradient step of a Polyak average of the student's weights; the average acts in "  \
    "rollouts and validation and is the saved policy (0: off, the raw weights; -1: the method's "  \
    "recommended, 0.995 for critiq and 0 for bc and dagger)", In(0, 0.9999).OrRecommended())       \
  /* Discriminator G(s, a) = P(the pair came from the teacher). */                                 \
  X(std::vector<int>, disc_hidden, (std::vector<int>{64, 64}), "discriminator hidden sizes", In(1, 65536)) \
  X(float, disc_lr, 1e-3f, "discriminator Adam learning rate", Above(0))                          \
  X(DiscInput, disc_input, DiscInput::kObservation,                                                \
    "what G sees beside the action: observation (the student's, normalised), or memory (memory "   \
    "gru, gate threshold: the observation and the acting student's GRU state after reading it, "    \
    "the state run over each sequence of the data from its start, so that G tells apart the "      \
    "states the features alias)", Any())                                                           \
  X(int, disc_steps, 500, "discriminator gradient steps per iteration", AtLeast(0))               \
  X(float, disc_label, 1.f,                                                                        \
    "the label of the teacher's samples in G's cross-entropy, the student's 1 - disc_label (1: "   \
    "hard labels; the authors' released code: 0.6)", InLeftOpen(0.5, 1))                   \
  /* Evaluation. */                                                                                \
  X(int, val_episodes, 30, "validation episodes per iteration (picks the best iterate)", AtLeast(1)) \
  X(int, select_top, 0,                                                                            \
    "the best iterates on validation, this many, are evaluated again on select_episodes fresh "    \
    "episodes and the most successful over both is saved (0: off, the best on validation)",       \
    In(0, 64))                                                                                     \
  X(int, select_episodes, 100, "select_top: the fresh episodes per candidate", AtLeast(1))        \
  X(int, eval_episodes, 100, "final test episodes", AtLeast(1))                                   \
  X(uint64_t, eval_seed, 12345, "test episodes' seed: the same for every run and method", Any())

struct ImitationConfig {
  CRITIQ_IMITATION_FIELDS(CRITIQ_DECLARE_FIELD)
};

constexpr int kImitationConfigVersion = 13;  // 2: settings declared once; 3: query_starts, demo_noise; 4: ema;
                                             // 5: select_top, select_episodes; 6: welsch_scale;
                                             // 7: label_discount; 8: label_baseline_steps;
                                             // 9: save_states; 10: gate, gate_*, disc_label;
                                             // 11: teacher; 12: memory, gru_hidden, bptt, seq_batch;
                                             // 13: disc_input

const FieldTable<ImitationConfig>& ImitationFields();
const std::vector<Preset<ImitationConfig>>& ImitationPresets();
void ApplyPreset(const std::string& name, ImitationConfig* c);

nlohmann::json ToJson(const ImitationConfig& c);
// Migrates every older version, then reads every setting; throws std::invalid_argument naming what is wrong.
ImitationConfig ImitationConfigFromJson(const nlohmann::json& j);
// The recommended demo_noise for CritiQ (docs/experiments/2026-12-16-asymmetric-critic.md).
constexpr float kCritiqDemoNoise = 0.2f;
// The recommended ema for CritiQ (docs/experiments/2026-12-16-critiq-weight-average.md).
constexpr float kCritiqEma = 0.995f;
// The recommended query_starts for CritiQ (the same experiment).
constexpr int kCritiqQueryStarts = 3;
// The recommended welsch_scale for CritiQ (docs/experiments/2026-12-17-critiq-welsch-loss.md).
constexpr float kCritiqWelschScale = 0.f;
// The recommended label_discount and label_baseline_steps for CritiQ
// (docs/experiments/2026-12-19-critiq-label-baseline.md).
constexpr float kCritiqLabelDiscount = 0.9f;
constexpr int kCritiqLabelBaselineSteps = 1000;
// The settings whose -1 means "the method's recommended" made explicit (what config.json records).
ImitationConfig Resolve(ImitationConfig c);
// Throws std::invalid_argument naming the bad field.
void Validate(const ImitationConfig& c);

}  // namespace critiq
