// A student network as a policy: input normalisation + Mlp, and policy.bin, the file format that
// carries both with the task it was trained for.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>

#include "core/enum_names.h"
#include "nn/mlp.h"
#include "policy/policy.h"

namespace critiq {

// Per-input affine normalisation x' = (x - mean) / std, fixed after it is fitted.
class BinaryWriter;
class BinaryReader;

struct Normalizer {
  Eigen::VectorXf mean;  // (dim)
  Eigen::VectorXf inv_std;  // (dim)

  // Features get their data's mean and std (floored); the trailing `flags` inputs stay as they are.
  static Normalizer Fit(const Eigen::MatrixXf& x, int flags);
  static Normalizer Identity(int dim);
  void Apply(const float* in, float* out) const;
  Eigen::MatrixXf Apply(const Eigen::MatrixXf& x) const;  // (dim, batch)

  // In checkpoints: mean and inv_std as two length-prefixed vectors. Get refuses other than
  // `dim` entries.
  void Put(BinaryWriter& w) const;
  void Get(BinaryReader& r, int dim);
};

// How the network's output becomes the action. Stored in policy.bin: never renumber.
enum class PolicyHead : uint32_t {
  kDirect = 0,        // output (A) is the action (tanh output layer: BC, DAgger, CritiQ)
  kTanhGaussian = 1,  // output (2A) is [mean, log_std]; the deterministic action is tanh(mean)
};

CRITIQ_ENUM_NAMES(View, {View::kStudent, "student"}, {View::kTeacher, "teacher"});

struct StudentNet {
  std::string task;  // the task it was trained for
  int num_options = 0;
  PolicyHead head = PolicyHead::kDirect;
  View view = View::kStudent;  // the observation it reads (kTeacher: a learned teacher)
  Normalizer norm;
  Mlp net;  // normalised student observation -> action (tanh output)
};

// policy.bin: magic "CRQPOL\0\1", uint32 version (2), task name, uint32 head, uint32 view, options,
// mean, inv_std, then the Mlp format (version 1 has no view: a student's). Loading refuses a bad magic, version, truncation or inconsistent shapes, naming the file.
void SaveStudent(const std::string& path, const StudentNet& s);
StudentNet LoadStudent(const std::string& path);

inline int NetActionDim(const StudentNet& s) {
  return s.head == PolicyHead::kTanhGaussian ? s.net.output_dim() / 2 : s.net.output_dim();
}
// The network's deterministic action at a raw observation of its view; x and y are scratch of
// the input and output sizes.
inline void NetAction(const StudentNet& s, const float* obs, float* x, float* y, InferWorkspace* ws, float* action) {
  s.norm.Apply(obs, x);
  s.net.Infer(x, y, ws);
  const int n = NetActionDim(s);
  for (int i = 0; i < n; ++i) action[i] = s.head == PolicyHead::kTanhGaussian ? std::tanh(y[i]) : y[i];
}

// Deterministic student: the network's action at the (normalised) student observation.
class MlpStudentPolicy : public StudentPolicy {
 public:
  explicit MlpStudentPolicy(const StudentNet& s)
      : s_(s), ws_(s.net.MakeWorkspace()), x_(s.net.input_dim()), y_(s.net.output_dim()) {}
  void ActStudent(const StudentObs& obs, Rng&, float* action) override {
    NetAction(s_, obs.x.data(), x_.data(), y_.data(), &ws_, action);
  }
  int action_dim() const { return NetActionDim(s_); }

 private:
  const StudentNet& s_;
  InferWorkspace ws_;
  Eigen::VectorXf x_, y_;
};

}  // namespace critiq
