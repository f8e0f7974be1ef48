// critiq+retry's head start, the settings init_policy, bc_dataset, init_bc_steps, bc_weight and
// critic_warmup of retry_config.h: the actor from a student's policy.bin, a fit of the actor to
// CritiQ's teacher-labelled pairs (critiq_dataset.h), and what each SAC update adds: the critics
// alone for a warm-up, then a decaying BC term on those pairs.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "policy/student.h"
#include "rl/retry_config.h"
#include "rng.h"
#include "sac/sac.h"

namespace critiq {

// Normalizer::Fit with each feature's std floored at `min_std`.
Normalizer FitFlooredNormalizer(const Eigen::MatrixXf& obs, int num_options, float min_std);

class HeadStart {
 public:
  // For a task of these widths; reads nothing yet.
  HeadStart(const RetryConfig& c, int obs_dim, int act_dim, int num_options);

  // Whether the run starts from an actor of its own (so the warm-up acts with it).
  bool active() const { return !c_.init_policy.empty() || c_.init_bc_steps > 0; }

  // In this order: a new run's actor and normaliser from init_policy; bc_dataset's pairs (every
  // run's); a new run's actor fit to them with init_bc_steps (a resumed run's actor and
  // normaliser are in its checkpoint). Errors name the file; `log` takes the fit's one line.
  void CopyPolicy(SacAgent* agent, Normalizer* norm, bool* norm_fitted) const;
  void ReadDataset();
  void FitActor(SacAgent* agent, Normalizer* norm, bool* norm_fitted,
                const std::function<void(const std::string&)>& log) const;

  // What update number `updates` adds to SAC: the critics alone for the first critic_warmup,
  // then the BC term on a batch drawn by the update's number (no generator to checkpoint).
  // The batch lives in this object until the next call.
  UpdateExtras Extras(int64_t updates, const Normalizer& norm);

 private:
  Eigen::Index DrawPair(Rng& rng) const;
  void SampleBatch(Rng& rng, const Normalizer& norm, Eigen::MatrixXf* obs, Eigen::MatrixXf* act) const;

  const RetryConfig& c_;
  const int obs_dim_, act_dim_, num_options_;
  Eigen::MatrixXf pairs_obs_, pairs_act_;  // the BC term's pairs, one per column (raw observations)
  std::vector<double> cumulative_;         // bc_label_weights: the running sums of their weights
  Eigen::MatrixXf batch_obs_, batch_act_;  // an update's BC batch (normalised observations)
};

}  // namespace critiq
