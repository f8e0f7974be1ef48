// A fixed set of worker threads for jobs of independent items: items go to whichever thread is
// free; every item owns the state it touches (a lane, a rollout slot), so results never depend
// on the assignment or the thread count.
#pragma once

#include <atomic>
#include <condition_variable>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace critiq {

class WorkerPool {
 public:
  explicit WorkerPool(int threads) {
    for (int slot = 1; slot < threads; ++slot) workers_.emplace_back([this, slot] { Loop(slot); });
  }
  ~WorkerPool() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
  }
  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Starts fn(item, slot) for items [0, n) on the background threads (slots 1..) and returns;
  // fn must live until Wait(). With no background threads nothing is allocated: Wait() runs it.
  template <typename F>
  void Launch(int n, F& fn) {
    if (workers_.empty()) {
      inline_n_ = n;
      inline_fn_ = &fn;
      inline_call_ = [](void* f, int i, int slot) { (*static_cast<F*>(f))(i, slot); };
      return;
    }
    auto job = std::make_shared<Job>();
    job->fn = [&fn](int i, int slot) { fn(i, slot); };
    job->n = n;
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = job;
      ++generation_;
    }
    wake_.notify_all();
  }
  // The calling thread (slot 0) takes what is left, then waits for every item; rethrows the
  // first exception an item threw.
  void Wait() {
    if (workers_.empty()) {
      const int n = inline_n_;
      inline_n_ = 0;
      for (int i = 0; i < n; ++i) inline_call_(inline_fn_, i, 0);
      return;
    }
    std::shared_ptr<Job> job;
    {
      std::lock_guard<std::mutex> lock(mu_);
      job = job_;
    }
    if (!job) return;
    Work(*job, 0);
    std::unique_lock<std::mutex> lock(job->mu);
    job->done.wait(lock, [&] { return job->finished == job->n; });
    if (job->error) std::rethrow_exception(job->error);
  }
  template <typename F>
  void Run(int n, F fn) {
    Launch(n, fn);
    Wait();
  }

 private:
  struct Job {
    std::function<void(int, int)> fn;
    int n = 0;
    std::atomic<int> next{0};
    int finished = 0;  // guarded by mu
    std::exception_ptr error;
    std::mutex mu;
    std::condition_variable done;
  };

  static void Work(Job& job, int slot) {
    for (;;) {
      const int i = job.next.fetch_add(1);
      if (i >= job.n) return;
      std::exception_ptr error;
      try {
        job.fn(i, slot);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(job.mu);
      if (error && !job.error) job.error = error;
      if (++job.finished == job.n) job.done.notify_all();
    }
  }
  void Loop(int slot) {
    uint64_t seen = 0;
    for (;;) {
      std::shared_ptr<Job> job;
      {
        std::unique_lock<std::mutex> lock(mu_);
        wake_.wait(lock, [&] { return quit_ || generation_ != seen; });
        if (quit_) return;
        seen = generation_;
        job = job_;
      }
      Work(*job, slot);
    }
  }

  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable wake_;
  std::shared_ptr<Job> job_;
  uint64_t generation_ = 0;
  bool quit_ = false;
  // The job when there are no background threads.
  int inline_n_ = 0;
  void* inline_fn_ = nullptr;
  void (*inline_call_)(void*, int, int) = nullptr;
};

}  // namespace critiq
