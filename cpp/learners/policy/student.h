// A student network as a policy: input normalisation + Mlp, and policy.bin, the file format that
// carries both with the task it was trained for.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>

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

struct StudentNet {
  std::string task;  // the task it was trained for
  int num_options = 0;
  PolicyHead head = PolicyHead::kDirect;
  Normalizer norm;
  Mlp net;  // normalised student observation -> action (tanh output)
};

// policy.bin: magic "CRQPOL\0\1", uint32 version, task name, uint32 head, options, mean, inv_std,
// then the Mlp format. Loading refuses a bad magic, version, truncation or inconsistent shapes, naming the file.
void SaveStudent(const std::string& path, const StudentNet& s);
StudentNet LoadStudent(const std::string& path);

// Deterministic student: the network's action at the (normalised) student observation.
class MlpStudentPolicy : public StudentPolicy {
 public:
  explicit MlpStudentPolicy(const StudentNet& s)
      : s_(s), ws_(s.net.MakeWorkspace()), x_(s.net.input_dim()), y_(s.net.output_dim()) {}
  void ActStudent(const StudentObs& obs, Rng&, float* action) override {
    s_.norm.Apply(obs.x.data(), x_.data());
    s_.net.Infer(x_.data(), y_.data(), &ws_);
    const int n = action_dim();
    for (int i = 0; i < n; ++i) {
      action[i] = s_.head == PolicyHead::kTanhGaussian ? std::tanh(y_[i]) : y_[i];
    }
  }
  int action_dim() const {
    return s_.head == PolicyHead::kTanhGaussian ? s_.net.output_dim() / 2 : s_.net.output_dim();
  }

 private:
  const StudentNet& s_;
  InferWorkspace ws_;
  Eigen::VectorXf x_, y_;
};

}  // namespace critiq
