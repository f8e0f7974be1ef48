#include "core/stop_signal.h"

#include <atomic>
#include <csignal>
#include <unistd.h>

namespace critiq {
namespace {

std::atomic<int> g_stop{0};  // 0: run; -1: asked without a signal; else the signal
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler needs a lock-free flag");

void OnSignal(int sig) {
  int expected = 0;
  if (!g_stop.compare_exchange_strong(expected, sig)) _exit(128 + sig);  // the second one
}

// SIGUSR1: the same request; repeats are ignored (a parent-death signal comes once per thread).
void OnParentDied(int sig) {
  int expected = 0;
  g_stop.compare_exchange_strong(expected, sig);
}

}  // namespace

void InstallStopHandlers() {
  struct sigaction sa = {};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  sa.sa_handler = OnParentDied;
  sigaction(SIGUSR1, &sa, nullptr);
}

bool StopRequested() { return g_stop.load(std::memory_order_relaxed) != 0; }
int StopSignal() {
  const int s = g_stop.load(std::memory_order_relaxed);
  return s > 0 ? s : 0;
}
void RequestStop(int signal) { g_stop.store(signal > 0 ? signal : -1); }
void ClearStop() { g_stop.store(0); }

}  // namespace critiq
