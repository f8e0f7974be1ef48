// CritiQ's discriminator G(s, a) = P(the pair came from the teacher): an MLP on [s; a] with a
// logit output, trained by binary cross-entropy on teacher pairs (label 1) against the student's
// own pairs (label 0); and the critical-state test on its scores. The authors' released gate
// (gate band) gives G a window of `window` pairs, [s_1; a_1; ...; s_W; a_W], and soft labels.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <vector>

#include "nn/mlp.h"
#include "nn/optim.h"
#include "rng.h"

namespace critiq {

using ConstMap = Eigen::Map<const Eigen::MatrixXf>;

class Discriminator {
 public:
  Discriminator(int obs_dim, int act_dim, const std::vector<int>& hidden, float lr, Rng& rng, int window = 1);

  // `steps` Adam steps on batches of half teacher pairs (obs, act: (d, n) and (A, n)) and half
  // student pairs; returns the mean loss.
  double Train(const ConstMap& teacher_obs, const ConstMap& teacher_act, const ConstMap& student_obs,
               const ConstMap& student_act, int steps, int batch, Rng& rng);
  // fill(idx, z, col): G's inputs of samples idx into z's columns from col on.
  using Fill = std::function<void(const std::vector<int>& idx, Eigen::MatrixXf* z, int col)>;
  // The same on samples made by `teacher` (n_teacher of them, labelled `label`) and `student`
  // (n_student, labelled 1 - label): windows, for the band gate.
  double TrainOn(int64_t n_teacher, const Fill& teacher, int64_t n_student, const Fill& student, int steps,
                 int batch, float label, Rng& rng);
  int input_dim() const { return (obs_dim_ + act_dim_) * window_; }
  // G on each column of [obs; act] ((d + A, n)): (1, n) in (0, 1).
  Eigen::MatrixXf Score(const Eigen::MatrixXf& pairs);
  // The mean of G over the columns (reduced as it is scored, without keeping the scores).
  double MeanScore(const Eigen::MatrixXf& pairs);
  // The student's adversarial term: d/d actions of -lambda * mean G(obs, actions) over the
  // batch, (A, n). G's own gradients are left zero (the student's loss does not train it).
  Eigen::MatrixXf ActionGradient(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& actions, float lambda);

  // G's weights and Adam state, for checkpoints (Load refuses another shape, naming `source`).
  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source);

 private:
  int obs_dim_, act_dim_, window_;
  Mlp net_;
  Adam adam_;
  Eigen::MatrixXf z_, dlogit_, labels_;
  std::vector<int> idx_, sidx_;
};

// The steps of one episode whose score is below kappa, in order (Algorithm 1's critical states).
std::vector<int> CriticalSteps(const float* scores, int n, float kappa);
// The authors' test: the first step at which `run` windows in a row had a score outside
// 0.5 +- band (scores: one per step, of the window ending there), else -1.
int BandCriticalStep(const float* scores, int n, float band, int run);
// G's input for the window of `window` pairs ending at step t of a sequence whose step k has
// observation obs.col(k) and action act.col(k), the sequence starting at step `start`: the steps
// before it are the first observation with zero actions (as the authors pad). Into z.col(col).
void FillWindow(const ConstMap& obs, const ConstMap& act, int64_t start, int64_t t, int window, Eigen::MatrixXf* z,
                int col);

// The appendix variant's start: the first critical step before the episode's last whose next
// state (a column of `episode`, (d, n)) is farther than `radius` from every column of `data`;
// -1 when there is none.
int RolloutStart(const std::vector<int>& critical, const ConstMap& episode, const ConstMap& data, float radius);
// Up to max_starts such steps, in order: the first and the last of them and others evenly spaced
// between (by their rank among them); empty when there is none.
std::vector<int> RolloutStarts(const std::vector<int>& critical, const ConstMap& episode, const ConstMap& data,
                               float radius, int max_starts);

float Sigmoid(float x);
// Uniform indices in [0, n) (the minibatch draws every learner here uses).
void SampleIndices(Rng& rng, int64_t n, int batch, std::vector<int>* idx);

}  // namespace critiq
