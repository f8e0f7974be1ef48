// The worker pool: every item runs exactly once on a valid slot, whatever the thread count; the
// pool is reusable job after job; the first exception an item throws reaches Wait().
#include "core/worker_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <vector>

namespace critiq {
namespace {

TEST(WorkerPool, EveryItemRunsOnceOnAValidSlotForAnyThreadCount) {
  for (int threads : {1, 2, 5}) {
    WorkerPool pool(threads);
    EXPECT_EQ(pool.threads(), threads);
    for (int job = 0; job < 3; ++job) {  // the same pool, job after job
      const int n = 1000 + job;
      std::vector<std::atomic<int>> runs(n);
      std::atomic<int> bad_slot{0};
      pool.Run(n, [&](int i, int slot) {
        runs[i].fetch_add(1);
        if (slot < 0 || slot >= threads) bad_slot.fetch_add(1);
      });
      for (int i = 0; i < n; ++i) ASSERT_EQ(runs[i].load(), 1) << "threads " << threads << " item " << i;
      EXPECT_EQ(bad_slot.load(), 0);
    }
  }
}

TEST(WorkerPool, PerItemResultsDoNotDependOnTheThreadCount) {
  auto compute = [](int threads) {
    WorkerPool pool(threads);
    std::vector<double> out(64);
    pool.Run(64, [&](int i, int) {
      double s = 0.0;
      for (int k = 1; k <= 1000 + i; ++k) s += 1.0 / (k * (i + 1.0));
      out[i] = s;
    });
    return out;
  };
  EXPECT_EQ(compute(1), compute(2));
  EXPECT_EQ(compute(1), compute(4));
}

TEST(WorkerPool, LaunchOverlapsTheCallersWorkAndWaitFinishesIt) {
  WorkerPool pool(2);
  std::atomic<int> sum{0};
  auto fn = [&](int i, int) { sum.fetch_add(i); };
  pool.Launch(100, fn);
  int mine = 0;
  for (int i = 0; i < 10; ++i) mine += i;  // the caller's own work meanwhile
  pool.Wait();
  EXPECT_EQ(sum.load(), 4950);
  EXPECT_EQ(mine, 45);
}

TEST(WorkerPool, TheFirstExceptionReachesWaitAndThePoolStaysUsable) {
  for (int threads : {1, 3}) {
    WorkerPool pool(threads);
    EXPECT_THROW(pool.Run(50, [](int i, int) {
      if (i == 17) throw std::runtime_error("item 17");
    }), std::runtime_error);
    std::atomic<int> runs{0};
    pool.Run(20, [&](int, int) { runs.fetch_add(1); });
    EXPECT_EQ(runs.load(), 20);
  }
}

}  // namespace
}  // namespace critiq
