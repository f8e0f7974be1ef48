// Student lanes.
#include "lanes/collector.h"

#include <cstring>
#include <stdexcept>

#include "sac/sac.h"

namespace critiq {
namespace {

// Appends a step to the lane's window-store steps of this chunk (obs: `n` values, then zeros up
// to the observation's width: a history's features without the flags), its action, reward and
// termination 0 until the step is taken.
void RecordSeqStep(Lane& l, const float* obs, int n, int d, int na, int context, bool first, bool taken) {
  l.seq_obs.insert(l.seq_obs.end(), obs, obs + n);
  l.seq_obs.insert(l.seq_obs.end(), d - n, 0.f);
  l.seq_state.insert(l.seq_state.end(), l.h.data(), l.h.data() + l.h.size());
  l.seq_first.push_back(first ? 1 : 0);
  l.seq_taken.push_back(taken ? 1 : 0);
  l.seq_context.push_back(context);
  l.seq_act.insert(l.seq_act.end(), na, 0.f);
  l.seq_reward.push_back(0.f);
  l.seq_terminal.push_back(0);
  ++l.seq_n;
}

void StartEpisode(Lane& l, const CollectContext& cx) {
  const bool from_bank = cx.bank && !cx.bank->items.empty() && l.rng.Uniform() >= cx.settings.reset_share;
  // Drawn from the lane's stream only when asked for, so other runs keep their numbers.
  const bool switched = !from_bank && cx.solved && cx.settings.switch_share > 0 && !cx.solved->items.empty() &&
                        l.rng.Uniform() < cx.settings.switch_share;
  if (cx.gru) {
    l.h.setZero(cx.gru->hidden_dim());
    l.history.clear();
  }
  if (from_bank) {
    const size_t j = cx.bank->SampleIndex(l.rng, cx.settings.by_level);
    l.env->Restore(cx.bank->items[j]);
    if (cx.settings.zero_velocities) l.env->ZeroVelocities();
    if (cx.gru) {
      // The student takes the episode up where the state's history left it; the window store
      // gets the history's steps (not taken: no loss on them, but gradients pass through).
      l.history = cx.bank->histories.at(j);
      const int f = cx.gru->input_dim(), d = static_cast<int>(l.x.size());
      for (size_t t = 0; t < l.history.size(); t += f) {
        RecordSeqStep(l, &l.history[t], f, d, l.env->action_dim(), l.env->context(), t == 0, false);
        cx.norm->ApplyHead(&l.history[t], f, l.x.data());
        cx.gru->Infer(l.x.data(), l.h.data(), &l.gru_ws);
      }
    }
  } else if (switched) {
    // The solved option is the snapshot's context; the episode's is one of the others, its
    // step count from 0.
    EnvSnapshot snap = cx.solved->Sample(l.rng, /*by_level=*/false);
    const int n = l.env->num_options();
    const int other = n > 1 ? l.rng.UniformInt(n - 1) : 0;
    snap.context = n > 1 ? (other >= snap.context ? other + 1 : other) : snap.context;
    snap.steps = 0;
    snap.done = false;
    l.env->Restore(snap);
  } else {
    l.env->Reset(l.rng.Next());
  }
  l.from_bank = from_bank || switched;
  l.start_tried = l.env->num_tried();
  l.in_episode = true;
  l.ep_return = 0.0;
  l.ep_length = 0;
  l.burst_left = 0;
  if (cx.settings.hindsight) {
    l.hs_obs.clear();
    l.hs_act.clear();
    l.hs_reward.clear();
    l.hs_done.assign(l.env->num_options(), 0);
    l.hs_done[l.env->context()] = 1;
    for (int j = 0; j < l.env->num_options(); ++j) {
      if (l.env->SucceedsFor(j)) l.hs_done[j] = 1;  // a switched start's solved option
    }
  }
  // Random starts: drawn from the lane's stream only when asked for, so other runs keep their numbers.
  if (!from_bank && cx.settings.start_burst_steps > 0) {
    l.burst_left = l.rng.UniformInt(cx.settings.start_burst_steps + 1);
  }
}

// The teacher's view `x` (features, then the one-hot) as if the context were `option`.
void SwapContext(float* x, int dim, int num_options, int option) {
  float* onehot = x + dim - num_options;
  for (int i = 0; i < num_options; ++i) onehot[i] = i == option ? 1.0f : 0.0f;
}

}  // namespace

void Collect(Lane& l, int steps, const CollectContext& cx) {
  Env& env = *l.env;
  const View view = cx.settings.view;
  const int d = env.obs_dim(view), na = env.action_dim();
  l.n = 0;
  l.n_visited = 0;
  l.ended.clear();
  const Gru* gru = cx.gru;
  const int f = gru ? gru->input_dim() : 0, hd = gru ? gru->hidden_dim() : 0;
  if (gru) {
    if (static_cast<int>(l.x.size()) != d) throw std::logic_error("Collect: the lane's scratch is the view's width");
    l.seq_n = 0;
    l.seq_obs.clear();
    l.seq_state.clear();
    l.seq_first.clear();
    l.seq_taken.clear();
    l.seq_context.clear();
    l.seq_act.clear();
    l.seq_reward.clear();
    l.seq_terminal.clear();
    if (l.gru_ws.empty()) l.gru_ws = gru->MakeWorkspace();  // (Infer sizes it for its GRU)
    if (l.h.size() != hd) l.h.setZero(hd);  // a new lane (a resumed one loads its state)
  }
  auto reserve = [&](int cap) {
    if (static_cast<int>(l.reward.size()) >= cap) return;
    l.obs.resize(static_cast<size_t>(cap) * d);
    l.next_obs.resize(static_cast<size_t>(cap) * d);
    l.act.resize(static_cast<size_t>(cap) * na);
    l.reward.resize(cap);
    l.terminal.resize(cap);
    l.steps.resize(cap);
    l.context.resize(cap);
  };
  reserve(steps + l.ring.n());  // every step, plus open entries flushed at an episode end
  auto emit_as = [&](int context, const float* o, const float* a, float r, const float* o2, bool terminal, int k) {
    if (l.n == static_cast<int>(l.reward.size())) reserve(2 * l.n + 16);  // hindsight's extra episodes
    const size_t t = static_cast<size_t>(l.n++);
    std::memcpy(&l.obs[t * d], o, sizeof(float) * d);
    std::memcpy(&l.act[t * na], a, sizeof(float) * na);
    std::memcpy(&l.next_obs[t * d], o2, sizeof(float) * d);
    l.reward[t] = r;
    l.terminal[t] = terminal ? 1 : 0;
    l.steps[t] = static_cast<uint8_t>(k);
    l.context[t] = context;
  };
  // Every transition the lane's ring emits belongs to the episode in progress (it empties at its end).
  auto emit = [&](const float* o, const float* a, float r, const float* o2, bool terminal, int k) {
    emit_as(env.context(), o, a, r, o2, terminal, k);
  };
  // A state in which option j was just solved, for switch_share's starts (with j as its context).
  auto offer_solved = [&](int j) {
    if (!cx.solved || cx.settings.switch_share <= 0) return;
    if (l.n_visited == static_cast<int>(l.visited.size())) l.visited.emplace_back();
    EnvSnapshot& snap = l.visited[l.n_visited++];
    env.Save(&snap);
    snap.context = j;
  };
  // The reward the buffer keeps for a step from o to o2 (the view's) as option `context`'s.
  const double shaping = cx.settings.shaping;
  auto shaped = [&](double r, const float* o, const float* o2, int context) {
    if (shaping == 0) return static_cast<float>(r);
    return static_cast<float>(r + shaping * (env.Potential(o2, context) - env.Potential(o, context)));
  };
  // Hindsight: the episode so far as option j's, ending with this step's success for j.
  const int num_options = env.num_options();
  std::vector<float> ho, ho2;
  auto relabel = [&](int j, float last_reward) {
    const int len = static_cast<int>(l.hs_reward.size());
    NStepRing ring(l.ring.n(), d, na, l.ring.gamma());
    ho.resize(d);
    ho2.resize(d);
    for (int t = 0; t < len; ++t) {
      const bool last = t == len - 1;
      std::memcpy(ho.data(), &l.hs_obs[static_cast<size_t>(t) * d], sizeof(float) * d);
      SwapContext(ho.data(), d, num_options, j);
      std::memcpy(ring.Open(ho.data()), &l.hs_act[static_cast<size_t>(t) * na], sizeof(float) * na);
      const float* next = last ? l.obs_next.data() : &l.hs_obs[static_cast<size_t>(t + 1) * d];
      std::memcpy(ho2.data(), next, sizeof(float) * d);
      SwapContext(ho2.data(), d, num_options, j);
      ring.Close(shaped(last ? last_reward : l.hs_reward[t], ho.data(), ho2.data(), j), ho2.data(), last, last,
                 [&](const float* o, const float* a, float r, const float* o2, bool terminal, int k) {
                   emit_as(j, o, a, r, o2, terminal, k);
                 });
    }
  };
  for (int t = 0; t < steps; ++t) {
    const bool starting = !l.in_episode;
    const int stored = l.seq_n;
    if (starting) StartEpisode(l, cx);
    // The episode's first step in the window store, unless a bank start's history came first.
    const bool first_stored = starting && l.seq_n == stored;
    env.Observe(view, &l.obs_now);
    if (cx.bank && l.ep_length % cx.settings.state_stride == 0 && !(l.from_bank && cx.settings.student_from_initial)) {
      if (l.n_visited == static_cast<int>(l.visited.size())) l.visited.emplace_back();
      if (gru && l.n_visited >= static_cast<int>(l.visited_history.size())) l.visited_history.resize(l.n_visited + 1);
      if (gru) l.visited_history[l.n_visited] = l.history;
      env.Save(&l.visited[l.n_visited++]);
    }
    float* a = l.ring.Open(l.obs_now.data());
    if (gru) {
      // The window store's step: the observation and the state before it; then the actor reads it.
      RecordSeqStep(l, l.obs_now.data(), d, d, na, env.context(), first_stored, true);
      cx.norm->ApplyHead(l.obs_now.data(), f, l.x.data());
      gru->Infer(l.x.data(), l.h.data(), &l.gru_ws);
      l.history.insert(l.history.end(), l.obs_now.data(), l.obs_now.data() + f);
    }
    // A burst's chance is drawn from the lane's stream only when burst_prob > 0, so runs without
    // bursts keep their numbers.
    bool random = cx.random;
    if (!random && l.burst_left == 0 && cx.settings.burst_prob > 0 && l.rng.Uniform() < cx.settings.burst_prob) {
      l.burst_left = cx.settings.burst_steps;
    }
    if (!random && l.burst_left > 0) {
      --l.burst_left;
      random = true;
    }
    if (random) {
      for (int i = 0; i < na; ++i) a[i] = static_cast<float>(l.rng.Uniform(-1.0, 1.0));
    } else {
      if (!gru) cx.norm->Apply(l.obs_now.data(), l.x.data());
      ActTanhGaussian(*cx.actor, gru ? l.h.data() : l.x.data(), false, cx.settings.log_std_min,
                      cx.settings.log_std_max, l.rng, &l.ws, l.head.data(), a);
    }
    if (cx.settings.hindsight) {
      l.hs_obs.insert(l.hs_obs.end(), l.obs_now.data(), l.obs_now.data() + d);
      l.hs_act.insert(l.hs_act.end(), a, a + na);
    }
    const StepResult sr = env.Step(a);
    env.Observe(view, &l.obs_next);
    if (gru) {
      // The window store's step, taken: its action, reward and termination.
      std::memcpy(&l.seq_act[static_cast<size_t>(l.seq_n - 1) * na], a, sizeof(float) * na);
      l.seq_reward[l.seq_n - 1] = static_cast<float>(sr.reward);
      l.seq_terminal[l.seq_n - 1] = sr.terminal() ? 1 : 0;
    }
    if (cx.settings.hindsight) {
      l.hs_reward.push_back(static_cast<float>(sr.reward));
      if (!sr.failure && !sr.diverged) {
        for (int j = 0; j < num_options; ++j) {
          if (l.hs_done[j] || !env.SucceedsFor(j)) continue;
          l.hs_done[j] = 1;
          relabel(j, static_cast<float>(env.RewardIfSucceeded(sr)));
          offer_solved(j);
        }
      }
    }
    if (sr.success) offer_solved(env.context());
    l.ring.Close(shaped(sr.reward, l.obs_now.data(), l.obs_next.data(), env.context()),
                 l.obs_next.data(), sr.terminal(), sr.done(), emit);
    l.ep_return += sr.reward;
    ++l.ep_length;
    if (sr.done()) {
      l.ended.push_back({l.ep_return, l.ep_length, sr.success, l.from_bank, l.start_tried});
      l.in_episode = false;
    }
  }
}

}  // namespace critiq
