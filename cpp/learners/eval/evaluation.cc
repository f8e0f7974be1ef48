// The evaluation loop shared by `evaluate`, `critiq_train` and `retry_train`.
#include "eval/evaluation.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "eval/rollout.h"
#include "rng.h"

namespace critiq {

uint64_t EpisodeSeed(uint64_t seed, int episode) {
  return Rng::Stream(seed, 0x100000 + static_cast<uint64_t>(episode)).Next();
}

EvalResult Evaluate(Env& env, Policy& policy, const EvalOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  const int n = env.num_options();
  const int horizon = opt.horizon > 0 ? opt.horizon : env.eval_horizon();
  EvalResult r;
  r.episodes = opt.episodes;
  r.explored_histogram.assign(n + 1, 0);
  r.needed_episodes.assign(n + 1, 0);
  r.needed_successes.assign(n + 1, 0);
  r.context_episodes.assign(n, 0);
  r.context_successes.assign(n, 0);
  r.successes_by_tried.assign(n + 1, 0);
  std::vector<float> action(env.action_dim());
  std::vector<std::vector<int>> orders(opt.episodes);
  std::vector<int> goals(opt.episodes, 0);
  std::vector<bool> succeeded(opt.episodes, false);
  std::vector<uint8_t> before(n);
  int successes = 0;
  double total_return = 0.0;
  int64_t total_length = 0;
  const int saved_horizon = env.horizon();
  env.set_horizon(horizon + opt.random_start_steps);
  auto last_report = t0;

  for (int ep = 0; ep < opt.episodes; ++ep) {
    const uint64_t seed = EpisodeSeed(opt.seed, ep);
    env.Reset(seed);
    policy.Reset();
    if (opt.on_reset) opt.on_reset(ep, env);
    Rng rng = Rng::Stream(seed, 2);  // the policy's and the perturbation's randomness
    std::vector<int>& order = orders[ep];  // options in the order this episode tried them
    double ret = 0.0;
    for (int i = 0; i < n; ++i) {
      if (env.tried()[i]) order.push_back(i);
    }
    const StepResult sr = Rollout(
        env, action.data(),
        [&](const Env& e, float* a) {
          if (e.steps() < opt.random_start_steps) {
            for (int i = 0; i < e.action_dim(); ++i) a[i] = static_cast<float>(rng.Uniform(-1.0, 1.0));
          } else {
            policy.Act(e, rng, a);
          }
          before = e.tried();
        },
        [&](const Env& e, const float* a, const StepResult& r) {
          ret += r.reward;
          if (opt.on_step) opt.on_step(ep, e, a, r);
          for (int i = 0; i < n; ++i) {
            if (!before[i] && e.tried()[i]) order.push_back(i);
          }
        });
    const int tried = env.num_tried();
    r.explored_histogram[tried] += 1;
    r.exploration_level = std::max(r.exploration_level, tried);
    goals[ep] = env.context();
    succeeded[ep] = sr.success;
    if (n > 0) r.context_episodes[env.context()] += 1;
    if (sr.success) {
      ++successes;
      r.successes_by_tried[tried] += 1;
      if (n > 0) r.context_successes[env.context()] += 1;
    }
    if (sr.diverged) ++r.diverged_episodes;
    total_return += ret;
    total_length += env.steps();
    r.env_steps += env.steps();
    const auto now = std::chrono::steady_clock::now();
    if (opt.progress && (std::chrono::duration<double>(now - last_report).count() > 2.0 ||
                         ep + 1 == opt.episodes)) {
      std::fprintf(stderr, "  evaluated %d/%d episodes, success %.2f\n", ep + 1, opt.episodes,
                   static_cast<double>(successes) / (ep + 1));
      last_report = now;
    }
  }
  env.set_horizon(saved_horizon);
  // The policy's search order: options by their mean position in the episodes that tried them
  // (never tried: last). An episode "needs" k options when its goal is k-th in that order, so
  // failures count too.
  std::vector<double> mean_pos(n, 1e9);
  for (int i = 0; i < n; ++i) {
    double sum = 0.0;
    int count = 0;
    for (const auto& o : orders) {
      const auto it = std::find(o.begin(), o.end(), i);
      if (it != o.end()) {
        sum += static_cast<double>(it - o.begin());
        ++count;
      }
    }
    if (count > 0) mean_pos[i] = sum / count;
  }
  r.search_order.resize(n);
  for (int i = 0; i < n; ++i) r.search_order[i] = i;
  std::stable_sort(r.search_order.begin(), r.search_order.end(),
                   [&](int a, int b) { return mean_pos[a] < mean_pos[b]; });
  for (int ep = 0; ep < opt.episodes && n > 0; ++ep) {
    const auto pos = std::find(r.search_order.begin(), r.search_order.end(), goals[ep]);
    const int needed = 1 + static_cast<int>(pos - r.search_order.begin());
    r.needed_episodes[needed] += 1;
    if (succeeded[ep]) r.needed_successes[needed] += 1;
  }
  const double e = std::max(1, opt.episodes);
  r.success_rate = successes / e;
  r.mean_return = total_return / e;
  r.mean_length = total_length / e;
  r.wall_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

nlohmann::json EvalToJson(const EvalResult& r) {
  nlohmann::json j;
  j["episodes"] = r.episodes;
  j["success_rate"] = r.success_rate;
  j["mean_return"] = r.mean_return;
  j["mean_length"] = r.mean_length;
  j["explored_histogram"] = r.explored_histogram;
  j["exploration_level"] = r.exploration_level;
  j["search_order"] = r.search_order;
  j["success_by_needed"] = {{"episodes", r.needed_episodes}, {"successes", r.needed_successes}};
  j["successes_by_tried"] = r.successes_by_tried;
  j["success_by_context"] = {{"episodes", r.context_episodes},
                             {"successes", r.context_successes}};
  j["diverged_episodes"] = r.diverged_episodes;
  j["env_steps"] = r.env_steps;
  j["wall_time_s"] = r.wall_time_s;
  return j;
}

GroupedEval EvaluateInGroups(WorkerPool& pool, const std::vector<std::unique_ptr<Env>>& envs,
                             const std::function<std::unique_ptr<Policy>()>& make_policy, int episodes, int groups,
                             uint64_t seed) {
  std::vector<EvalResult> results(groups);
  pool.Run(groups, [&](int g, int slot) {
    EvalOptions eo;
    eo.episodes = episodes / groups + (g < episodes % groups ? 1 : 0);
    eo.seed = Rng::Stream(seed, g).Next();
    if (eo.episodes == 0) return;
    const std::unique_ptr<Policy> policy = make_policy();
    results[g] = Evaluate(*envs[slot], *policy, eo);
  });
  double successes = 0.0, returns = 0.0;
  GroupedEval out;
  for (const EvalResult& r : results) {
    successes += r.success_rate * r.episodes;
    returns += r.mean_return * r.episodes;
    out.exploration_level = std::max(out.exploration_level, r.exploration_level);
  }
  out.success_rate = successes / episodes;
  out.mean_return = returns / episodes;
  return out;
}

nlohmann::json FinalJson(const std::string& task, const std::string& policy, uint64_t seed,
                         std::optional<uint64_t> eval_seed, int options,
                         const EvalResult& test) {
  nlohmann::json j;
  j["task"] = task;
  j["policy"] = policy;
  j["seed"] = seed;
  if (eval_seed) j["eval_seed"] = *eval_seed;
  j["options"] = options;
  j.update(EvalToJson(test));
  return j;
}

}  // namespace critiq
