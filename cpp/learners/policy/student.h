// A student network as a policy: input normalisation + Mlp, and policy.bin, the file format that
// carries both with the task it was trained for.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>

#include "core/enum_names.h"
#include "nn/gru.h"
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
  // The first n inputs only (n at most dim): a recurrent student's features without the flags.
  void ApplyHead(const float* in, int n, float* out) const;
  Eigen::MatrixXf Apply(const Eigen::MatrixXf& x) const;  // (dim, batch)
  void ApplyInPlace(Eigen::MatrixXf* x) const;            // (dim, batch), without allocating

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

// What a student remembers of its episode. Stored in policy.bin: never renumber.
enum class Memory : uint32_t {
  kFlags = 0,  // the task's tried flags end its observation (the hand-written memory)
  kGru = 1,    // no flags: a GRU over the features carries the episode, the Mlp reads its state
  kNone = 2,   // no flags and no memory: an Mlp of the features (the control)
};
CRITIQ_ENUM_NAMES(Memory, {Memory::kFlags, "flags"}, {Memory::kGru, "gru"}, {Memory::kNone, "none"});
// Whether the student's observation ends with the flags (EnvOptions::student_flags).
inline bool HasFlags(Memory m) { return m == Memory::kFlags; }

struct StudentNet {
  std::string task;  // the task it was trained for
  int num_options = 0;
  PolicyHead head = PolicyHead::kDirect;
  View view = View::kStudent;  // the observation it reads (kTeacher: a learned teacher)
  Memory memory = Memory::kFlags;
  Normalizer norm;  // of the observation it reads (without flags unless memory is kFlags)
  Gru gru;          // kGru: normalised observation -> state; else empty
  Mlp net;          // normalised observation (kGru: the GRU's state) -> action

  // Every weight, the GRU's (kGru) then the Mlp's, in their GetParams() orders.
  int64_t NumParams() const;
  std::vector<float> GetParams() const;
  void SetParams(const std::vector<float>& params);  // size must be NumParams()
};

// policy.bin: magic "CRQPOL\0\1", uint32 version (3), task name, uint32 head, uint32 view,
// uint32 memory, options, mean, inv_std, with memory gru the Gru format (gru.h), then the Mlp
// format (version 2 has no memory: flags; version 1 no view either: a student's). Loading refuses
// a bad magic, version, truncation or inconsistent shapes, naming the file.
void SaveStudent(const std::string& path, const StudentNet& s);
StudentNet LoadStudent(const std::string& path);

inline int NetActionDim(const StudentNet& s) {
  return s.head == PolicyHead::kTanhGaussian ? s.net.output_dim() / 2 : s.net.output_dim();
}
// The observation size the network reads.
inline int NetObsDim(const StudentNet& s) { return static_cast<int>(s.norm.mean.size()); }
// The head's deterministic action from the network's output y.
inline void HeadAction(const StudentNet& s, const float* y, float* action) {
  const int n = NetActionDim(s);
  for (int i = 0; i < n; ++i) action[i] = s.head == PolicyHead::kTanhGaussian ? std::tanh(y[i]) : y[i];
}
// The network's deterministic action at a raw observation of its view; x and y are scratch of
// the input and output sizes. Memory kGru needs StudentNetPolicy (it carries the state).
inline void NetAction(const StudentNet& s, const float* obs, float* x, float* y, InferWorkspace* ws, float* action) {
  s.norm.Apply(obs, x);
  s.net.Infer(x, y, ws);
  HeadAction(s, y, action);
}

// Deterministic student: the network's action at the (normalised) student observation; with
// memory kGru the GRU's state goes on from step to step and Reset() zeroes it.
class StudentNetPolicy : public StudentPolicy {
 public:
  explicit StudentNetPolicy(const StudentNet& s)
      : s_(s), ws_(s.net.MakeWorkspace()), x_(NetObsDim(s)), y_(s.net.output_dim()) {
    if (s.memory == Memory::kGru) {
      h_ = Eigen::VectorXf::Zero(s.gru.hidden_dim());
      gru_ws_ = s.gru.MakeWorkspace();
    }
  }
  void Reset() override { h_.setZero(); }
  void ActStudent(const StudentObs& obs, Rng&, float* action) override {
    if (s_.memory != Memory::kGru) return NetAction(s_, obs.x.data(), x_.data(), y_.data(), &ws_, action);
    s_.norm.Apply(obs.x.data(), x_.data());
    s_.gru.Infer(x_.data(), h_.data(), &gru_ws_);
    s_.net.Infer(h_.data(), y_.data(), &ws_);
    HeadAction(s_, y_.data(), action);
  }
  int action_dim() const { return NetActionDim(s_); }
  // Memory gru: the GRU's state after the last ActStudent (zero after Reset).
  const Eigen::VectorXf& state() const { return h_; }

 private:
  const StudentNet& s_;
  InferWorkspace ws_;
  Eigen::VectorXf x_, y_, h_;
  std::vector<float> gru_ws_;
};

}  // namespace critiq
