// SAC's gradient steps of a run.
#include "rl/updater.h"

#include <chrono>
#include <limits>
#include <stdexcept>

namespace critiq {
namespace {
constexpr int64_t kMaxSkippedInARow = 1000;  // then the run stops: something is badly wrong
}  // namespace

void Updater::Run(int64_t n, int round, RunState* s, RoundSums* sums, const std::string& resume_hint) {
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t k = 0; k < n; ++k) {
    const bool recurrent = s->agent->recurrent();
    const int64_t attempt = s->agent->updates() + s->agent->skipped_updates() + 1;
    const bool inject = run_.inject_nan_every > 0 && attempt % run_.inject_nan_every == 0;
    SacStats st;
    if (recurrent) {
      // A recurrent actor's: windows alone, with n_step steps past the loss's for the targets.
      s->seqs.Sample(s->update_rng, c_.seq_batch, c_.burn_in, c_.bptt, c_.n_step, &sb_);
      if (c_.normalize || s->norm_fitted) {
        s->norm.ApplyInPlace(&sb_.obs);
      }
      if (inject) sb_.reward.setConstant(std::numeric_limits<float>::quiet_NaN());
      st = s->agent->Update(sb_, c_.n_step, s->update_rng);
    } else {
      s->buffer.Sample(s->update_rng, c_.batch, &tb_);
      if (c_.normalize || s->norm_fitted) {
        s->norm.ApplyInPlace(&tb_.obs);
        s->norm.ApplyInPlace(&tb_.next_obs);
      }
      if (inject) tb_.reward(0, 0) = std::numeric_limits<float>::quiet_NaN();
      st = s->agent->Update(tb_, s->update_rng, head_start_->Extras(s->agent->updates(), s->norm));
    }
    if (st.skipped) {
      if (++skipped_in_a_row_ >= kMaxSkippedInARow) {
        throw std::runtime_error(std::to_string(kMaxSkippedInARow) +
                                 " updates in a row had a non-finite loss or gradient (round " + std::to_string(round) +
                                 "); the networks were left as they were" + resume_hint);
      }
      continue;
    }
    skipped_in_a_row_ = 0;
    sums->critic += st.critic_loss;
    sums->actor += st.actor_loss;
    sums->alpha_loss += st.alpha_loss;
    sums->entropy += st.entropy;
    sums->q += st.q_mean;
    ++sums->n_stats;
  }
  sums->update_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace critiq
