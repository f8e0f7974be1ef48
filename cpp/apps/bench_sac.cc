// build/bench_sac: SAC training throughput on Pendulum, one thread, through the same TrainRetry
// the binaries run (env step, action sampling, replay, one update per step), plus the bare
// update rate, its flop rate, and this core's multiply-add peak: the update rate no code can pass
// at this batch and these sizes. Prints a table, then one line of JSON.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench_rate.h"
#include "cli.h"
#include "rl/retry.h"
#include "sac/sac.h"

namespace {

// Updates per second of SacAgent::Update on a fixed random batch (median of 5 rounds).
double UpdateRate(const std::vector<int>& hidden, int batch, double seconds) {
  critiq::Rng rng(1);
  critiq::SacConfig sc;
  sc.hidden = hidden;
  sc.gamma = 0.99f;
  critiq::SacAgent agent(3, 1, sc, rng);
  critiq::ReplayBuffer buf(3, 1, 4096);
  for (int i = 0; i < 4096; ++i) {
    const float o[3] = {static_cast<float>(rng.Uniform(-1, 1)), static_cast<float>(rng.Uniform(-1, 1)),
                        static_cast<float>(rng.Uniform(-8, 8))};
    const float a = static_cast<float>(rng.Uniform(-1, 1));
    buf.Add(o, &a, static_cast<float>(-rng.Uniform(0, 16)), o, false);
  }
  critiq::TransitionBatch tb;
  buf.Sample(rng, batch, &tb);
  return critiq::MedianRate(seconds, [&]() { agent.Update(tb, rng); });
}

// The widest float vector the build's target has, as Eigen's products use it: 16 floats with
// AVX-512, 8 with AVX, 4 with SSE only.
#if defined(__AVX512F__)
constexpr int kLanes = 16;
constexpr const char* kSimd = "avx512";
#elif defined(__AVX__)
constexpr int kLanes = 8;
#if defined(__FMA__)
constexpr const char* kSimd = "avx2+fma";
#else
constexpr const char* kSimd = "avx";
#endif
#else
constexpr int kLanes = 4;
constexpr const char* kSimd = "sse";
#endif

// Flops per second of one core doing nothing but independent multiply-adds on vectors of the
// build's widest width (one fused instruction each where the build has FMA, as the matrix
// products use): the ceiling for any of the update's products, on every ISA the build targets
// (median of 5 rounds). Its own timing loop, not MedianRate's:
// through a lambda GCC folds the constants into memory operands, one load per multiply-add,
// and the measured peak drops by 5%.
double MultiplyAddPeak(double seconds) {
  using Clock = std::chrono::steady_clock;
  typedef float Vec __attribute__((vector_size(4 * kLanes)));
  constexpr int kChains = 10;  // independent accumulators: more than latency x issue width
  constexpr int64_t kInner = 1 << 20;
  std::vector<double> rates;
  float sink = 0.f;
  for (int round = 0; round < 5; ++round) {
    Vec acc[kChains];
    for (int i = 0; i < kChains; ++i) acc[i] = Vec{} + static_cast<float>(i);
    const Vec m = Vec{} + 0.999f, c = Vec{} + 0.001f;
    int64_t n = 0;
    const auto t0 = Clock::now();
    double elapsed = 0.0;
    while (elapsed < seconds / 5) {
      for (int64_t k = 0; k < kInner; ++k) {
#pragma GCC unroll 10
        for (int i = 0; i < kChains; ++i) acc[i] = acc[i] * m + c;
      }
      n += kInner;
      elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
    }
    for (int i = 0; i < kChains; ++i) sink += acc[i][0];
    rates.push_back(n * kChains * 2.0 * kLanes / elapsed);  // lanes x (multiply + add)
  }
  if (sink == 12345.f) std::printf(" ");  // keeps the chains alive
  std::sort(rates.begin(), rates.end());
  return rates[2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("Benchmark SAC on Pendulum: env steps/s with one update per step, one thread.");
  int64_t steps = 10000;
  int64_t warmup = 100;
  int batch = 256;
  std::vector<int> hidden = {64, 64};
  double seconds = 2.0;
  uint64_t seed = 0;
  app.add_option("--steps", steps, "env steps of the training run")->check(CLI::Range(int64_t{1}, int64_t{100000000}))->capture_default_str();
  app.add_option("--warmup", warmup, "random-action steps before updates start (SB3's learning_starts)")->capture_default_str();
  app.add_option("--batch", batch, "minibatch size")->check(CLI::Range(1, 1 << 16))->capture_default_str();
  app.add_option("--hidden", hidden, "hidden sizes of actor and critics")->delimiter(',')->capture_default_str();
  app.add_option("--seconds", seconds, "time for the bare update measurement")->check(CLI::Range(0.001, 3600.0))->capture_default_str();
  app.add_option("--seed", seed, "training seed")->capture_default_str();

  return critiq::RunMain(app, argc, argv, [&]() {
    critiq::RetryConfig c;
    critiq::ApplyPreset("pendulum-sb3", &c);  // plain one-step SAC, as the peers measured
    c.seed = seed;
    c.steps = steps;
    c.warmup = std::min(warmup, steps);
    c.batch = batch;
    c.buffer = std::max<int64_t>(steps, 1);
    c.sac.hidden = hidden;
    critiq::RunOptions run;
    run.progress = false;
    const critiq::RetryResult r = critiq::TrainRetry(c, "", run);
    const critiq::RetryRow& row = r.rows.back();
    const double steps_per_s = r.env_steps / row.time_train_s;
    const double update_rate = UpdateRate(hidden, batch, seconds);
    const double peak = MultiplyAddPeak(seconds);
    critiq::Rng rng(0);
    critiq::SacConfig sc;
    sc.hidden = hidden;
    sc.gamma = 0.99f;
    const double update_flops =
        2.0 * critiq::SacAgent(3, 1, sc, rng).UpdateMultiplyAddsPerSample() * batch;
    std::string net;
    for (size_t i = 0; i < hidden.size(); ++i) net += (i ? "x" : "") + std::to_string(hidden[i]);
    std::printf("%-10s %6s %8s %10s %14s %12s %14s %13s %12s %9s %12s %15s\n", "net", "batch",
                "steps", "train s", "env steps/s", "update share", "bare updates/s",
                "MFLOP/update", "GFLOP/s", "simd", "peak GFLOP/s", "ceiling upd/s");
    std::printf("%-10s %6d %8lld %10.2f %14.0f %11.0f%% %14.0f %13.1f %12.1f %9s %12.1f %15.0f\n",
                net.c_str(), batch, static_cast<long long>(r.env_steps), row.time_train_s,
                steps_per_s, 100.0 * row.time_update_s / row.time_train_s, update_rate,
                update_flops / 1e6, update_rate * update_flops / 1e9, kSimd, peak / 1e9,
                peak / update_flops);
    const nlohmann::json j = {{"bench", "sac_pendulum"}, {"net", net}, {"batch", batch},
                              {"threads", 1}, {"steps", r.env_steps}, {"warmup", c.warmup},
                              {"updates", r.updates}, {"train_s", row.time_train_s},
                              {"env_steps_per_s", steps_per_s}, {"bare_updates_per_s", update_rate},
                              {"final_return", r.test.mean_return},
                              {"update_flops", update_flops},
                              {"update_gflops_per_s", update_rate * update_flops / 1e9},
                              {"simd", kSimd}, {"peak_gflops_per_s", peak / 1e9},
                              {"ceiling_updates_per_s", peak / update_flops}};
    std::printf("%s\n", j.dump().c_str());
    return 0;
  });
}
