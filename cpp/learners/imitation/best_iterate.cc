// The iterate an imitation run returns.
#include "imitation/best_iterate.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "eval/evaluation.h"
#include "rng.h"

namespace critiq {

void BestIterate::Offer(const ImitationConfig& c, const ImitationRow& row, const std::vector<ImitationRow>& rows,
                        const StudentNet& acting) {
  if (row.val_success >= val_success) {  // ties go to the later iterate (more data)
    val_success = row.val_success;
    params = acting.GetParams();
    iteration = row.iteration;
  }
  if (c.select_top == 0) return;
  auto at = std::find_if(top.begin(), top.end(),
                         [&](const Candidate& k) { return row.val_success >= rows[k.iteration].val_success; });
  top.insert(at, Candidate{row.iteration, acting.GetParams()});
  if (static_cast<int>(top.size()) > c.select_top) top.pop_back();
}

nlohmann::json BestIterate::Select(const ImitationConfig& c, Env& env, const StudentNet& student,
                                   const std::vector<ImitationRow>& rows,
                                   const std::function<void(const std::string&)>& log) {
  nlohmann::json out = nlohmann::json::array();
  if (top.empty()) return out;
  const auto t0 = std::chrono::steady_clock::now();
  StudentNet s = student;
  EvalOptions eo;
  eo.episodes = c.select_episodes;
  eo.seed = Rng::Stream(c.seed, 0x5E1EC7).Next();
  double best = -1.0;
  for (const Candidate& cand : top) {
    s.SetParams(cand.params);
    StudentNetPolicy policy(s);
    const EvalResult e = Evaluate(env, policy, eo);
    const double val = rows[cand.iteration].val_success;
    const double successes = val * c.val_episodes + e.success_rate * c.select_episodes;
    const double rate = successes / (c.val_episodes + c.select_episodes);
    out.push_back({{"iteration", cand.iteration}, {"val_success", val},
                   {"select_success", e.success_rate}, {"success", rate}});
    if (rate > best || (rate == best && cand.iteration > iteration)) {
      best = rate;
      params = cand.params;
      iteration = cand.iteration;
    }
  }
  char line[160];
  std::snprintf(line, sizeof(line), "selection: iteration %d of %zu candidates (%.2f over %d episodes), %.0f s",
                iteration, top.size(), best, c.val_episodes + c.select_episodes,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  log(line);
  return out;
}

}  // namespace critiq
