// The benchmarks' timing loop: calls per second of a body, as the median of 5 timed rounds.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <vector>

namespace critiq {

// Calls per second of `body`: the median of 5 rounds of seconds/5 each, after a warm-up call.
template <typename F>
double MedianRate(double seconds, F&& body) {
  using Clock = std::chrono::steady_clock;
  body();
  std::vector<double> rates;
  for (int round = 0; round < 5; ++round) {
    int64_t calls = 0;
    const auto start = Clock::now();
    double elapsed = 0.0;
    // Check the clock every `chunk` calls, so that reading it costs nothing measurable.
    for (int64_t chunk = 1; elapsed < seconds / 5; chunk = std::min<int64_t>(2 * chunk, 4096)) {
      for (int64_t i = 0; i < chunk; ++i) body();
      calls += chunk;
      elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    }
    rates.push_back(calls / elapsed);
  }
  std::sort(rates.begin(), rates.end());
  return rates[2];
}

}  // namespace critiq
