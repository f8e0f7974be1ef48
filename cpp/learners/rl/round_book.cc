// A run's bookkeeping over its state: lanes and teacher rollouts in, rows and counters out.
#include "rl/round_book.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace critiq {
namespace {

bool AllFinite(const float* p, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(p[i])) return false;
  }
  return true;
}

}  // namespace

void MergeLane(const Lane& l, int lane, int obs_dim, int act_dim, RunState* s, RetryRow* row, RoundSums* sums) {
  const bool recurrent = s->agent->recurrent();
  const int hd = recurrent ? s->agent->memory().hidden : 0;
  for (int t = 0; t < l.n; ++t) {
    const float* o = &l.obs[static_cast<size_t>(t) * obs_dim];
    const float* o2 = &l.next_obs[static_cast<size_t>(t) * obs_dim];
    const float* a = &l.act[static_cast<size_t>(t) * act_dim];
    if (!AllFinite(o, obs_dim) || !AllFinite(o2, obs_dim) || !AllFinite(a, act_dim) || !std::isfinite(l.reward[t])) {
      ++s->nonfinite_transitions;
      continue;
    }
    s->buffer.Add(o, a, l.reward[t], o2, l.terminal[t] != 0, l.steps[t], l.context[t]);
  }
  for (int t = 0; recurrent && t < l.seq_n; ++t) {
    const float* o = &l.seq_obs[static_cast<size_t>(t) * obs_dim];
    const float* a = &l.seq_act[static_cast<size_t>(t) * act_dim];
    if (!AllFinite(o, obs_dim) || !AllFinite(a, act_dim) || !std::isfinite(l.seq_reward[t])) continue;  // counted with its transition
    s->seqs.Add(lane, o, &l.seq_state[static_cast<size_t>(t) * hd], l.seq_context[t], l.seq_first[t] != 0,
                l.seq_taken[t] != 0, a, l.seq_reward[t], l.seq_terminal[t] != 0);
  }
  for (int k = 0; k < l.n_visited; ++k) {
    s->student.Offer(l.visited[k], s->bank_rng, recurrent ? &l.visited_history[k] : nullptr);
  }
  for (const EpisodeEnd& e : l.ended) {
    ++row->train_episodes;
    sums->ret += e.ret;
    sums->successes += e.success ? 1 : 0;
    sums->bank_starts += e.from_bank ? 1 : 0;
    if (!e.from_bank) {
      ++sums->initial_starts;
      sums->initial_successes += e.success ? 1 : 0;
    } else if (e.start_tried > 0) {
      ++sums->recovery_starts;
      sums->recovery_successes += e.success ? 1 : 0;
    }
  }
}

int AddSuccessfulRollouts(const std::vector<TeacherRollout>& ro, RunState* s, const std::vector<const History*>* starts) {
  int ok = 0;
  History h;
  for (size_t i = 0; i < ro.size(); ++i) {
    const TeacherRollout& r = ro[i];
    s->teacher_env_steps += r.steps;
    if (!r.success) continue;
    ++ok;
    if (!s->bank.histories_kept) {
      for (int k = 0; k < r.n_states; ++k) s->bank.Offer(r.states[k], s->bank_rng);
      continue;
    }
    if (r.n_states == 0) continue;
    if (r.steps == 0 || r.features.empty() || r.features.size() % r.steps != 0) {
      throw std::logic_error("AddSuccessfulRollouts: a recurrent actor's bank needs the rollouts' features");
    }
    const size_t f = r.features.size() / r.steps;
    for (int k = 0; k < r.n_states; ++k) {
      h = starts ? *(*starts)[i] : History();
      const auto before = r.features.begin() + static_cast<std::ptrdiff_t>(static_cast<size_t>(k) * r.stride * f);
      h.insert(h.end(), r.features.begin(), before);
      s->bank.Offer(r.states[k], s->bank_rng, &h);
    }
  }
  return ok;
}

void FillRow(const RunState& s, int64_t updates, double alpha, int64_t skipped_updates, const RoundSums& sums,
             RetryRow* row) {
  RetryRow& r = *row;
  r.env_steps = s.env_steps;
  r.teacher_env_steps = s.teacher_env_steps;
  r.updates = updates;
  if (sums.n_stats > 0) {
    r.loss_critic = sums.critic / sums.n_stats;
    r.loss_actor = sums.actor / sums.n_stats;
    r.loss_alpha = sums.alpha_loss / sums.n_stats;
    r.entropy = sums.entropy / sums.n_stats;
    r.q_mean = sums.q / sums.n_stats;
  }
  r.alpha = alpha;
  if (r.train_episodes > 0) {
    r.train_return = sums.ret / r.train_episodes;
    r.train_success = static_cast<double>(sums.successes) / r.train_episodes;
    r.train_bank_starts = static_cast<double>(sums.bank_starts) / r.train_episodes;
  }
  if (sums.initial_starts > 0) r.train_success_initial = static_cast<double>(sums.initial_successes) / sums.initial_starts;
  if (sums.recovery_starts > 0) r.train_success_recovery = static_cast<double>(sums.recovery_successes) / sums.recovery_starts;
  r.bank_size = static_cast<int64_t>(s.bank.items.size());
  if (!s.bank.items.empty()) {  // states with at least one option tried: all but level 0
    r.bank_recovery_share = static_cast<double>(r.bank_size - s.bank.level_count[0]) / s.bank.items.size();
  }
  r.student_states = static_cast<int64_t>(s.student.items.size());
  r.skipped_updates = skipped_updates;
  r.nonfinite_transitions = s.nonfinite_transitions;
}

LiveCounters RoundCounters(const RunState& s, int64_t steps, int64_t updates, double wall_time_s, const RetryRow& row,
                           const RoundSums& sums) {
  LiveCounters lc;
  lc.fraction = static_cast<double>(s.env_steps) / std::max<int64_t>(1, steps);
  lc.env_steps = static_cast<double>(s.env_steps);
  lc.teacher_env_steps = static_cast<double>(s.teacher_env_steps);
  lc.updates = static_cast<double>(updates);
  int64_t episodes = row.train_episodes;
  for (const RetryRow& r : s.rows) episodes += r.train_episodes;
  lc.episodes = static_cast<double>(episodes);
  lc.wall_time_s = wall_time_s;
  if (row.train_episodes > 0) {
    lc.recent_return = sums.ret / row.train_episodes;
    lc.recent_success = static_cast<double>(sums.successes) / row.train_episodes;
  }
  return lc;
}

Mlp WeightsOnly(const Mlp& src) {
  Mlp m(src.sizes(), src.hidden_activation(), src.output_activation());
  m.CopyFrom(src);
  return m;
}

std::vector<float> ActorParams(const SacAgent& agent) {
  std::vector<float> p = agent.recurrent() ? agent.actor_gru().GetParams() : std::vector<float>();
  const std::vector<float> mlp = agent.actor().GetParams();
  p.insert(p.end(), mlp.begin(), mlp.end());
  return p;
}

StudentNet ActorStudent(const RunState& s, const std::string& task, int num_options, View view,
                        const std::vector<float>* params) {
  StudentNet out;
  out.view = view;
  out.task = task;
  out.num_options = num_options;
  out.head = PolicyHead::kTanhGaussian;
  out.norm = s.norm;
  out.net = WeightsOnly(s.agent->actor());
  if (s.agent->recurrent()) {
    const Gru& g = s.agent->actor_gru();
    const int f = g.input_dim();
    out.memory = Memory::kGru;
    out.norm.mean = s.norm.mean.head(f);
    out.norm.inv_std = s.norm.inv_std.head(f);
    out.gru = Gru(f, g.hidden_dim());
    out.gru.CopyFrom(g);
  }
  if (params) out.SetParams(*params);
  return out;
}

bool TargetHeld(const std::vector<RetryRow>& rows, const RetryRow& current, double target, int rounds) {
  const int before = rounds - 1;
  if (target <= 0.0 || current.val_success < target || static_cast<int>(rows.size()) < before) return false;
  for (size_t i = rows.size() - before; i < rows.size(); ++i) {
    if (rows[i].val_success < target) return false;
  }
  return true;
}

}  // namespace critiq
