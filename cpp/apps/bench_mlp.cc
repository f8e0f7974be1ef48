// build/bench_mlp: single-thread throughput of an MLP training step (forward, MSE, backward, Adam)
// and of single-sample Infer, at the learners' sizes; the same for the GRU layer over a window
// of steps (backpropagation through them). Prints tables, then one line of JSON.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "bench_rate.h"
#include "cli.h"
#include "core/settings.h"
#include "nn/gru.h"
#include "nn/mlp.h"
#include "nn/optim.h"
#include "rng.h"

namespace {

using critiq::Activation;
using critiq::Mlp;

Eigen::MatrixXf RandomMatrix(int rows, int cols, critiq::Rng& rng) {
  Eigen::MatrixXf m(rows, cols);
  for (int64_t k = 0; k < m.size(); ++k) m.data()[k] = static_cast<float>(rng.Uniform(-1.0, 1.0));
  return m;
}

struct BenchResult {
  std::string net;
  int64_t params;
  double train_steps_per_s;
  double infer_calls_per_s;
};

BenchResult BenchNet(const std::vector<int>& sizes, int batch, double seconds, uint64_t seed) {
  critiq::Rng rng(seed);
  Mlp net(sizes, Activation::kRelu, Activation::kTanh, rng);
  critiq::Adam adam(net, {1e-4f});
  const Eigen::MatrixXf x = RandomMatrix(sizes.front(), batch, rng);
  const Eigen::MatrixXf target = RandomMatrix(sizes.back(), batch, rng);
  Eigen::MatrixXf dy;
  const double train = critiq::MedianRate(seconds, [&]() {
    net.ZeroGrad();
    critiq::MseLoss(net.Forward(x), target, &dy);
    net.Backward(dy);
    adam.Step(net);
  });

  critiq::InferWorkspace ws = net.MakeWorkspace();
  std::vector<float> y(sizes.back());
  int column = 0;
  volatile float sink = 0.f;  // keeps the calls from being optimised away
  const double infer = critiq::MedianRate(seconds, [&]() {
    net.Infer(x.col(column).data(), y.data(), &ws);
    sink = sink + y[0];
    column = (column + 1) % batch;
  });
  return {net.Describe(), net.NumParams(), train, infer};
}

// A GRU training step: `steps` steps of `batch` sequences forward, MSE on every step's output,
// backward through the steps, Adam; Infer: one step of one sample.
BenchResult BenchGru(int in, int hidden, int steps, int batch, double seconds, uint64_t seed) {
  critiq::Rng rng(seed);
  critiq::Gru gru(in, hidden, rng);
  critiq::Adam adam(gru, {1e-4f});
  const Eigen::MatrixXf x = RandomMatrix(in, steps * batch, rng);
  const Eigen::MatrixXf target = RandomMatrix(hidden, steps * batch, rng);
  const Eigen::MatrixXf h0 = Eigen::MatrixXf::Zero(hidden, batch);
  Eigen::MatrixXf dy;
  const double train = critiq::MedianRate(seconds, [&]() {
    gru.ZeroGrad();
    critiq::MseLoss(gru.Forward(x, h0, steps), target, &dy);
    gru.Backward(dy);
    adam.Step(gru);
  });
  std::vector<float> ws = gru.MakeWorkspace();
  std::vector<float> h(hidden, 0.f);
  int column = 0;
  volatile float sink = 0.f;
  const double infer = critiq::MedianRate(seconds, [&]() {
    gru.Infer(x.col(column).data(), h.data(), &ws);
    sink = sink + h[0];
    column = (column + 1) % static_cast<int>(x.cols());
  });
  return {gru.Describe(), gru.NumParams(), train, infer};
}

// "32,64,64,8" -> {32, 64, 64, 8}, read as the trainers read --hidden; throws
// std::invalid_argument on anything else.
std::vector<int> ParseSizes(const std::string& spec, const std::string& flag = "--net") {
  using Sizes = critiq::settings_detail::Codec<std::vector<int>>;
  const std::vector<int> sizes = Sizes::Parse(spec, flag);
  Sizes::Check(sizes, critiq::In(1, 1 << 16), flag);
  if (sizes.size() < 2) throw std::invalid_argument(flag + ": '" + spec + "' needs an input and an output size");
  return sizes;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("Benchmark the MLP and the GRU: training steps/s (forward + MSE + backward + Adam) at a "
               "batch (the GRU's through a window of steps), and single-sample Infer calls/s, one thread.");
  int batch = 256;
  double seconds = 2.0;
  uint64_t seed = 0;
  std::vector<std::string> net_specs, gru_specs;
  int seq_len = 16, gru_batch = 32;
  app.add_option("--batch", batch, "training batch size")->check(CLI::Range(1, 1 << 20))->capture_default_str();
  app.add_option("--seconds", seconds, "time per measurement (median of 5 rounds)")
      ->check(CLI::Range(0.001, 3600.0))->capture_default_str();
  app.add_option("--seed", seed, "initialisation and data seed")->capture_default_str();
  app.add_option("--net", net_specs,
                 "layer sizes of an MLP to measure, e.g. 32,64,64,8 (repeatable; without --net or --gru: "
                 "32,64,64,8 and 32,256,256,8)");
  app.add_option("--gru", gru_specs,
                 "input and hidden size of a GRU to measure, e.g. 32,64 (repeatable; without --net or --gru: "
                 "32,64 and 32,256)");
  app.add_option("--seq-len", seq_len, "GRU training: steps per sequence, backpropagated through")
      ->check(CLI::Range(1, 1 << 16))->capture_default_str();
  app.add_option("--gru-batch", gru_batch, "GRU training: sequences per batch")
      ->check(CLI::Range(1, 1 << 20))->capture_default_str();

  return critiq::RunMain(app, argc, argv, [&]() {
    // The defaults measure both; a --net alone measures MLPs only, a --gru alone GRUs only.
    const bool defaults = net_specs.empty() && gru_specs.empty();
    std::vector<std::vector<int>> nets;
    if (defaults) nets = {{32, 64, 64, 8}, {32, 256, 256, 8}};
    for (const std::string& spec : net_specs) nets.push_back(ParseSizes(spec));
    nlohmann::json results = nlohmann::json::array();
    if (!nets.empty()) {
      std::printf("%-22s %8s %6s %14s %9s %14s %8s\n", "net", "params", "batch", "train steps/s", "us/step",
                  "infer calls/s", "us/call");
    }
    for (const auto& sizes : nets) {
      const BenchResult r = BenchNet(sizes, batch, seconds, seed);
      std::printf("%-22s %8lld %6d %14.0f %9.1f %14.0f %8.2f\n", r.net.c_str(),
                  static_cast<long long>(r.params), batch, r.train_steps_per_s,
                  1e6 / r.train_steps_per_s, r.infer_calls_per_s, 1e6 / r.infer_calls_per_s);
      results.push_back({{"net", r.net},
                         {"params", r.params},
                         {"train_steps_per_s", r.train_steps_per_s},
                         {"infer_calls_per_s", r.infer_calls_per_s}});
    }
    std::vector<std::vector<int>> grus;
    if (defaults) grus = {{32, 64}, {32, 256}};
    for (const std::string& spec : gru_specs) {
      grus.push_back(ParseSizes(spec, "--gru"));
      if (grus.back().size() != 2) throw std::invalid_argument("--gru: '" + spec + "' must be INPUT,HIDDEN");
    }
    nlohmann::json gru_results = nlohmann::json::array();
    if (!grus.empty()) {
      std::printf("%s%-22s %8s %6s %14s %9s %14s %8s\n", nets.empty() ? "" : "\n", "gru", "params", "steps",
                  "train steps/s", "us/step", "infer calls/s", "us/call");
    }
    for (const auto& g : grus) {
      const BenchResult r = BenchGru(g[0], g[1], seq_len, gru_batch, seconds, seed);
      std::printf("%-22s %8lld %6d %14.0f %9.1f %14.0f %8.2f\n", r.net.c_str(), static_cast<long long>(r.params),
                  seq_len, r.train_steps_per_s, 1e6 / r.train_steps_per_s, r.infer_calls_per_s,
                  1e6 / r.infer_calls_per_s);
      gru_results.push_back({{"net", r.net},
                             {"params", r.params},
                             {"train_steps_per_s", r.train_steps_per_s},
                             {"infer_calls_per_s", r.infer_calls_per_s}});
    }
    const nlohmann::json j = {{"bench", "mlp"}, {"batch", batch}, {"threads", 1}, {"seconds", seconds},
                              {"results", results}, {"gru_seq_len", seq_len}, {"gru_batch", gru_batch},
                              {"gru_results", gru_results}};
    std::printf("%s\n", j.dump().c_str());
    return 0;
  });
}
