// A GRU layer on Eigen (float), torch.nn.GRU's cell: explicit Forward/Backward over a sequence
// (backpropagation through the time steps it is given; a caller truncates by the windows it
// passes), a single-step Infer for rollouts, seeded PyTorch-style init, and the parameter blocks
// the optimisers (optim.h) step.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "nn/mlp.h"
#include "rng.h"

namespace critiq {

// The cell, gates in torch's order (r, z, n), each of `hidden` rows:
//   r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
//   z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
//   n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
//   h' = (1 - z) * n + z * h
// A sequence of T steps of a batch of B is column-major (features, T * B): step t's samples are
// columns t * B .. t * B + B - 1.
class Gru {
 public:
  Gru() = default;
  // Weights are zero until Init().
  Gru(int input_dim, int hidden_dim);
  Gru(int input_dim, int hidden_dim, Rng& rng);  // then Init(rng)

  // torch.nn.GRU's default: every weight and bias ~ U(-1/sqrt(hidden), 1/sqrt(hidden)), in
  // parameter block order (w_ih, w_hh, b_ih, b_hh; each column-major). Zeroes the gradients.
  void Init(Rng& rng);

  // x (in, steps * batch), h0 (hidden, batch) -> every step's h (hidden, steps * batch). Keeps
  // the caches for Backward.
  const Eigen::MatrixXf& Forward(const Eigen::MatrixXf& x, const Eigen::MatrixXf& h0, int steps);
  // dh (hidden, steps * batch): d loss / d each step's output h of the last Forward (a loss on
  // the last state alone puts its gradient in the last step's columns). Adds into the parameter
  // gradients; returns d loss / d x (in, steps * batch); dh0() is d loss / d h0 afterwards.
  const Eigen::MatrixXf& Backward(const Eigen::MatrixXf& dh);
  const Eigen::MatrixXf& dh0() const { return dh0_; }
  void ZeroGrad();

  // One step of one sample: h (hidden) becomes the next state for input x (in), without
  // allocating once ws has MakeWorkspace()'s size; safe from many threads on a const Gru, each
  // with its own workspace (the gates and the state, aligned: AlignedScratch in mlp.h). x and h
  // must not overlap.
  void Infer(const float* x, float* h, std::vector<float>* ws) const;
  std::vector<float> MakeWorkspace() const { return std::vector<float>(7 * hidden_ + kAlignSlack); }

  int input_dim() const { return input_; }
  int hidden_dim() const { return hidden_; }
  // e.g. "gru 8-32".
  std::string Describe() const;

  // Parameters: 4 blocks (w_ih (3H, in), w_hh (3H, H), b_ih (3H), b_hh (3H)), flattened in that
  // order, as torch's weight_ih_l0, weight_hh_l0, bias_ih_l0, bias_hh_l0 (torch's are row-major:
  // transpose the weights to compare).
  int64_t NumParams() const;
  int num_param_blocks() const { return 4; }
  ParamBlock param_block(int i);
  std::vector<float> GetParams() const;
  void SetParams(const std::vector<float>& params);  // size must be NumParams()
  std::vector<float> GetGrads() const;
  // The weights of `source`, of the same sizes (else std::invalid_argument), without allocating;
  // gradients and caches stay as they are.
  void CopyFrom(const Gru& source);
  // Every weight finite; every gradient finite. Without allocating.
  bool ParamsFinite() const;
  bool GradsFinite() const;
  // Every step's h of the last Forward (hidden, steps * batch).
  const Eigen::MatrixXf& output() const { return h_; }

  // The file format: magic "CRQGRU\0\1", uint32 version (1), uint32 input and hidden sizes,
  // uint64 parameter count, the parameters in GetParams() order (float32, little endian).
  // LoadFrom refuses a bad magic or version, absurd sizes, a count that does not match them,
  // truncation and non-finite values, naming `source`.
  void SaveTo(std::ostream& out) const;
  static Gru LoadFrom(std::istream& in, const std::string& source);

  const Eigen::MatrixXf& w_ih() const { return w_ih_; }
  const Eigen::MatrixXf& w_hh() const { return w_hh_; }

 private:
  int input_ = 0, hidden_ = 0;
  Eigen::MatrixXf w_ih_, w_hh_, dw_ih_, dw_hh_;  // (3H, in), (3H, H) and their gradients
  Eigen::VectorXf b_ih_, b_hh_, db_ih_, db_hh_;  // (3H)
  // Caches of the last Forward (steps_ steps of batch_ columns each).
  int steps_ = 0, batch_ = 0;
  Eigen::MatrixXf x_;        // (in, T B) the input, for dw_ih
  Eigen::MatrixXf h0_;       // (H, B)
  Eigen::MatrixXf h_;        // (H, T B) outputs
  Eigen::MatrixXf gates_;    // (3H, T B) r, z, n after their nonlinearities
  Eigen::MatrixXf hn_;       // (H, T B) W_hn h_prev + b_hn, before r multiplies it
  // Backward's buffers.
  Eigen::MatrixXf dgi_;      // (3H, T B) d loss / d (W_ih x + b_ih)
  Eigen::MatrixXf gh_;       // (3H, B) Forward's W_hh h_prev + b_hh of one step
  Eigen::MatrixXf dgh_;      // (3H, T B) d loss / d (W_hh h_prev + b_hh)
  Eigen::MatrixXf hprev_;    // (H, T B) each step's previous state
  Eigen::MatrixXf dx_, dh0_, dnext_;
};

}  // namespace critiq
