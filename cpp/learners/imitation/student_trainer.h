// The imitation learners' networks and how the student is trained on the aggregated pairs: the
// student's optimiser and weight average (ema), the discriminator G, the imitation loss (MSE or
// Welsch's), the label weights (label_discount, label_baseline_steps) and CritiQ's adversarial
// term -lambda * E_student[G(s, pi(s))].
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "imitation/discriminator.h"
#include "imitation/imitation_config.h"
#include "io/critiq_dataset.h"
#include "nn/optim.h"
#include "policy/student.h"
#include "rng.h"

namespace critiq {

class StudentTrainer {
 public:
  // Trains `*student` (its normaliser set by the caller); `check_stop` is called every 64 steps
  // of a long loop (it throws to stop the run).
  StudentTrainer(const ImitationConfig& c, int obs_dim, int act_dim, StudentNet* student,
                 std::function<void()> check_stop);

  // The student and G, in this order from `rng` (a resumed run loads their weights over them).
  void Build(Rng& rng, const std::string& task, int num_options);
  // retrain: the student from fresh weights and a fresh optimiser.
  void Reinit(Rng& rng);

  // The student that acts (rollouts, validation, the saved policy): the weight average when
  // ema > 0, else the trained weights themselves.
  const StudentNet& Acting();

  // `steps` steps of the imitation loss on `data` (Welsch's at welsch_scale > 0, else the MSE),
  // each pair weighted by LabelWeights over the batch's mean weight when discount < 1; with
  // `adversarial`, CritiQ's term on `student_states` (obs_dim, visits; normalised). Returns the
  // loss floor: the MSE over (up to 4096 of) the data after training.
  double Train(const CritiqDataset& data, const Eigen::MatrixXf& student_states, int steps, bool adversarial,
               float welsch_scale, float discount, Rng& rng);

  // Each pair's discount^(its steps to go), or with label_baseline_steps > 0 discount^(its steps
  // to go - the mean steps to go at its observation), at most 20 (AWR's clip). `nobs`: the
  // pairs' normalised observations.
  std::vector<float> LabelWeights(const CritiqDataset& data, const ConstMap& nobs, float discount, Rng& rng);

  Discriminator& disc() { return *disc_; }
  Adam& adam() { return *adam_; }
  Adam& gru_adam() { return *gru_adam_; }  // memory gru: the GRU's optimiser
  std::vector<float>& average() { return average_; }  // ema > 0: in StudentNet::GetParams() order

 private:
  // Memory gru: `steps` steps of the mean squared error on the labelled pairs of seq_batch of
  // the data's sequences (data.sequence_start) drawn whole, the GRU's state from zero at each
  // one's start, back through windows of bptt steps; each pair weighted as LabelWeights says
  // when `weight` is given. Returns the loss floor (unweighted) over up to 64 of them.
  double TrainSequences(const CritiqDataset& data, const ConstMap& nobs, const std::vector<float>& weight, int steps,
                        Rng& rng);
  // The loss on sequences `pick` (their first pair and length): with `grads`, the gradients are
  // added into the student's.
  double SequenceLoss(const CritiqDataset& data, const ConstMap& nobs, const ConstMap& acts,
                      const std::vector<float>& weight, const std::vector<std::pair<int64_t, int>>& pick,
                      bool grads);
  std::vector<float> MeanStepsToGo(const CritiqDataset& data, const ConstMap& nobs, Rng& run_rng);
  void UpdateAverage();

  const ImitationConfig& c_;
  const int obs_dim_, act_dim_;
  StudentNet* student_;
  std::function<void()> check_stop_;
  AdamConfig adam_cfg_;
  std::unique_ptr<Adam> adam_, gru_adam_;
  std::optional<Discriminator> disc_;
  std::vector<float> average_;
  StudentNet acting_;  // ema > 0: the student with the average's weights
  Eigen::MatrixXf xb_, yb_, sb_, dpred_;
  Eigen::MatrixXf seq_x_, seq_y_, seq_h_;  // memory gru: a batch's inputs, d loss / d h, the carried state
  std::vector<int> idx_, sidx_;
};

// Memory gru: the student's GRU state after reading each column of `nobs` (normalised
// observations of sequences, in order; the state from zero where sequence_start is 1), as
// StudentNetPolicy carries it through an episode: (gru hidden, columns).
Eigen::MatrixXf SequenceStates(const StudentNet& s, const ConstMap& nobs, const std::vector<uint8_t>& sequence_start);

// The columns idx of src, into out.
void Gather(const ConstMap& src, const std::vector<int>& idx, Eigen::MatrixXf* out);

}  // namespace critiq
