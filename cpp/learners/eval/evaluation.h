// Evaluation as the paper does it: success over fixed-seed episodes whose contexts are drawn
// uniformly from the seed, plus how many options each episode tried.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/worker_pool.h"
#include "env.h"
#include "policy/policy.h"
#include "policy/student.h"

namespace critiq {

struct EvalOptions {
  int episodes = 100;           // test episodes
  uint64_t seed = 0;            // episode i starts from EpisodeSeed(seed, i)
  int horizon = 0;              // 0 = the task's evaluation horizon
  int random_start_steps = 0;   // uniform random actions before the policy takes over
  bool progress = false;        // progress lines on stderr
  // Called after every step of every episode (traces of rollouts); may be empty.
  std::function<void(int episode, const Env& env, const float* action, const StepResult& r)>
      on_step;
  // Called after every episode's reset, before its first step (rendering); may be empty.
  std::function<void(int episode, const Env& env)> on_reset;
};

struct EvalResult {
  int episodes = 0;
  double success_rate = 0.0;
  double mean_return = 0.0;
  double mean_length = 0.0;
  std::vector<int> explored_histogram;  // episodes by number of options tried, 0..N
  int exploration_level = 0;            // the most options tried in any episode
  // The policy's search order (options by their mean position among those tried), and success
  // grouped by how many options the episode needed: k when its goal is k-th in that order
  // (index 0 unused). Failed episodes count too.
  std::vector<int> search_order;
  std::vector<int> needed_episodes, needed_successes;
  std::vector<int> context_episodes, context_successes;  // by goal option
  // Successful episodes by how many options they had tried when they succeeded, 0..N (entry N:
  // found at the last option, so every option was tried). Per episode, unlike needed_*.
  std::vector<int> successes_by_tried;
  int diverged_episodes = 0;
  int64_t env_steps = 0;
  double wall_time_s = 0.0;
};

uint64_t EpisodeSeed(uint64_t seed, int episode);

EvalResult Evaluate(Env& env, Policy& policy, const EvalOptions& options);

// The fields of final.json that every binary writes.
nlohmann::json EvalToJson(const EvalResult& r);

// A policy on `episodes` episodes split into `groups` seed streams of `seed` (stream g gets the
// g-th share), run side by side on `pool`, one of `envs` per worker slot and a policy from
// `make_policy` per stream: the streams' success rate and mean return over all episodes, and the
// highest exploration level.
struct GroupedEval {
  double success_rate = 0.0, mean_return = 0.0;
  int exploration_level = 0;
};
GroupedEval EvaluateInGroups(WorkerPool& pool, const std::vector<std::unique_ptr<Env>>& envs,
                             const std::function<std::unique_ptr<Policy>()>& make_policy, int episodes, int groups,
                             uint64_t seed);

// The fields of final.json every binary writes: what ran and its test evaluation. Training runs
// give eval_seed (the test seed beside the training seed); evaluate, whose seed is the test
// seed, gives none.
nlohmann::json FinalJson(const std::string& task, const std::string& policy, uint64_t seed,
                         std::optional<uint64_t> eval_seed, int options, const EvalResult& test);

}  // namespace critiq
