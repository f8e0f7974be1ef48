// Preemption: a stop request (what SIGTERM and SIGINT make) leaves a checkpoint from which
// --resume gives the numbers of an uninterrupted run, bit for bit, for both learners and at
// every kind of moment: inside a ReTRy round, at its boundary, twice in one run; inside an
// imitation iteration (back to the last one), before the first checkpoint (nothing to resume).
#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <fstream>

#include "core/stop_signal.h"
#include "imitation/imitation.h"
#include "io/binary_io.h"
#include "rl/retry.h"
#include "rl/retry_checkpoint.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;
using testutil::FinalWithoutTimes;
using testutil::FreshDir;
using testutil::ReadAll;

RunOptions Quiet() {
  RunOptions r;
  r.progress = false;
  return r;
}
RunOptions StopAt(int64_t env_steps) {
  RunOptions r = Quiet();
  r.request_stop_at = env_steps;
  return r;
}
RunOptions Resume() {
  RunOptions r = Quiet();
  r.resume = true;
  return r;
}

// metrics.csv without its wall-clock columns (time/*, wall_time_s): the numbers only.
std::string MetricsWithoutTimes(const fs::path& dir) {
  std::ifstream in(dir / "metrics.csv");
  std::string line, out;
  std::vector<bool> keep;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string cell;
    size_t i = 0;
    const bool header = keep.empty();
    while (std::getline(ss, cell, ',')) {
      if (header) keep.push_back(cell.rfind("time/", 0) != 0 && cell != "wall_time_s");
      if (i < keep.size() && keep[i]) out += cell + ",";
      ++i;
    }
    out += "\n";
  }
  return out;
}

// The files a finished run leaves, compared with the uninterrupted run's.
void ExpectSameRun(const fs::path& a, const fs::path& b, const std::string& what) {
  EXPECT_EQ(FinalWithoutTimes(a), FinalWithoutTimes(b)) << what;
  EXPECT_EQ(ReadAll(a / "policy.bin"), ReadAll(b / "policy.bin")) << what;
  EXPECT_EQ(MetricsWithoutTimes(a), MetricsWithoutTimes(b)) << what;
  EXPECT_EQ(ReadAll(a / "config.json"), ReadAll(b / "config.json")) << what;
  EXPECT_FALSE(fs::exists(a / "checkpoint.bin")) << what;
}

class StopTest : public ::testing::Test {
 protected:
  void SetUp() override { ClearStop(); }
  void TearDown() override { ClearStop(); }
};

RetryConfig CoinRetry(const std::string& method) {
  RetryConfig c;
  ApplyPreset("coin-small", &c);
  c.method = ParseEnum<RetryMethod>(method, "method");
  c.n_step = 3;  // open n-step entries cross the checkpoint
  return c;
}

TEST_F(StopTest, RetryStoppedAnywhereResumesToTheSameNumbers) {
  // coin-small: 3 rounds of 1,000 steps, chunks of 2 x 25 steps, 500 warm-up steps.
  for (const std::string method : {"retry", "sac"}) {
    const RetryConfig c = CoinRetry(method);
    const fs::path full = FreshDir("critiq_stop_full_" + method);
    TrainRetry(c, full.string(), Quiet());
    // Inside the warm-up, inside round 2, at the end of round 2 (a round boundary), in the last
    // chunk but one (a request during the last goes on to the test: stopping would save nothing).
    for (const int64_t at : {300, 1700, 2000, 2940}) {
      const std::string what = method + " stopped at " + std::to_string(at);
      const fs::path cut = FreshDir("critiq_stop_cut_" + method);
      const RetryResult stopped = TrainRetry(c, cut.string(), StopAt(at));
      ASSERT_TRUE(stopped.stopped) << what;
      EXPECT_GE(stopped.env_steps, at) << what;
      EXPECT_LT(stopped.env_steps, at + 50) << what;  // at the next chunk boundary
      EXPECT_EQ(stopped.rows.size(), static_cast<size_t>(at / 1000)) << what;
      EXPECT_TRUE(fs::exists(cut / "checkpoint.bin")) << what;
      EXPECT_FALSE(fs::exists(cut / "final.json")) << what;
      ClearStop();
      const RetryResult r = TrainRetry(RetryConfig(), cut.string(), Resume());
      EXPECT_FALSE(r.stopped) << what;
      ExpectSameRun(cut, full, what);
    }
  }
}

// On push (a free-jointed block), stopped inside round 2, after the bank's first teacher phase:
// the lanes' states come back from snapshots. A snapshot of the qpos MuJoCo had normalised made
// the resumed round's statistics differ (found by critiq-chaos).
TEST_F(StopTest, RetryOnPushStoppedInsideARoundResumesToTheSameNumbers) {
  RetryConfig c;
  c.task = "push";
  c.method = RetryMethod::kRetry;
  c.steps = 4000;
  c.rounds = 2;
  c.warmup = 1000;
  c.teacher_episodes = 4;
  c.teacher_rollouts = 6;
  c.val_episodes = 4;
  c.eval_episodes = 10;
  const fs::path full = FreshDir("critiq_stop_push_full");
  TrainRetry(c, full.string(), Quiet());
  const fs::path cut = FreshDir("critiq_stop_push_cut");
  ASSERT_TRUE(TrainRetry(c, cut.string(), StopAt(2300)).stopped);
  ClearStop();
  EXPECT_FALSE(TrainRetry(RetryConfig(), cut.string(), Resume()).stopped);
  ExpectSameRun(cut, full, "push stopped at 2300");
}

TEST_F(StopTest, RetryStoppedThreeTimesResumesToTheSameNumbers) {
  const RetryConfig c = CoinRetry("retry");
  const fs::path full = FreshDir("critiq_stop_twice_full");
  TrainRetry(c, full.string(), Quiet());
  const fs::path cut = FreshDir("critiq_stop_twice_cut");
  ASSERT_TRUE(TrainRetry(c, cut.string(), StopAt(1210)).stopped);  // inside round 2
  ClearStop();
  RunOptions again = Resume();
  again.request_stop_at = 2000;  // then at its end
  const RetryResult b = TrainRetry(RetryConfig(), cut.string(), again);
  ASSERT_TRUE(b.stopped);
  EXPECT_EQ(b.env_steps, 2000);
  ClearStop();
  // A signal already there when the run resumes: it stops before its first step.
  RequestStop(SIGTERM);
  const RetryResult s = TrainRetry(RetryConfig(), cut.string(), Resume());
  EXPECT_TRUE(s.stopped);
  EXPECT_EQ(s.stop_signal, SIGTERM);
  EXPECT_EQ(s.env_steps, 2000);
  ClearStop();
  TrainRetry(RetryConfig(), cut.string(), Resume());
  ExpectSameRun(cut, full, "stopped three times");
}

// Older checkpoints still resume: a version-2 one (before the round in progress was kept) is
// one stopped at a round boundary; versions 3 to 5 lack the later sections.
TEST_F(StopTest, RetryVersionTwoToFiveCheckpointsStillResume) {
  const RetryConfig c = CoinRetry("retry");
  const fs::path full = FreshDir("critiq_stop_v2_full");
  TrainRetry(c, full.string(), Quiet());
  const fs::path cut = FreshDir("critiq_stop_v2_cut");
  RunOptions stop = Quiet();
  stop.checkpoint_every_s = 0;
  stop.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainRetry(c, cut.string(), stop).stopped);
  const std::string saved = ReadAll(CheckpointPath(cut.string()));
  const Magic magic = {'C', 'R', 'Q', 'C', 'K', 'P', 'T', '\1'};
  for (const uint32_t version : {2u, 3u, 4u, 5u}) {
    // Rewrite it as that version wrote it. Before the end marker version 6 holds a byte that
    // says whether the actor is recurrent (0 here), which version 5 lacked; before it version 5
    // holds the lanes' hindsight episodes (a uint32 lane count: 0 without hindsight), which
    // version 4 lacked; before them the lanes' bursts (a uint64 count, an int32 each: all 0
    // without bursts), which version 3 lacked; version 2 also lacked the "round in progress"
    // byte before them.
    WriteFileAtomic(CheckpointPath(cut.string()), saved);
    std::string payload = ReadCheckpointPayload(CheckpointPath(cut.string()));
    ASSERT_EQ(payload[payload.size() - 9], '\0');
    payload.erase(payload.size() - 9, 1);
    if (version == 5) {
      WriteFramedFile(CheckpointPath(cut.string()), magic, version, payload);
      TrainRetry(RetryConfig(), cut.string(), Resume());
      ExpectSameRun(cut, full, "version 5");
      continue;
    }
    const size_t hindsight = sizeof(uint32_t);
    ASSERT_EQ(payload.substr(payload.size() - 8 - hindsight, hindsight), std::string(hindsight, '\0'));
    payload.erase(payload.size() - 8 - hindsight, hindsight);
    if (version == 4) {
      WriteFramedFile(CheckpointPath(cut.string()), magic, version, payload);
      TrainRetry(RetryConfig(), cut.string(), Resume());
      ExpectSameRun(cut, full, "version 4");
      continue;
    }
    const size_t bursts = sizeof(uint64_t) + sizeof(int32_t) * c.lanes;
    std::string none(bursts, '\0');  // the count c.lanes (little-endian), then zeros
    none[0] = static_cast<char>(c.lanes);
    ASSERT_EQ(payload.substr(payload.size() - 8 - bursts, bursts), none);
    payload.erase(payload.size() - 8 - bursts, bursts);
    if (version == 2) {
      ASSERT_EQ(payload[payload.size() - 9], '\0');
      payload.erase(payload.size() - 9, 1);
    }
    WriteFramedFile(CheckpointPath(cut.string()), magic, version, payload);
    TrainRetry(RetryConfig(), cut.string(), Resume());
    ExpectSameRun(cut, full, version == 2 ? "version 2" : "version 3");
  }
}

ImitationConfig CoinImitation(const std::string& method) {
  ImitationConfig c;
  ApplyPreset("coin-small", &c);
  c.method = ParseEnum<ImitationMethod>(method, "method");
  c.iterations = 4;
  c.val_episodes = 10;
  c.eval_episodes = 20;
  // The label baseline's fit still runs every iteration (and resumes), on 2% of its default
  // steps: under ASan the default made this test take over 300 s (100 steps: 298 s).
  c.label_baseline_steps = 20;
  return c;
}

TEST_F(StopTest, ImitationStoppedInsideAnIterationResumesToTheSameNumbers) {
  for (const std::string method : {"critiq", "dagger", "critiq+select"}) {
    ImitationConfig c = CoinImitation(method == "critiq+select" ? "critiq" : method);
    if (method == "critiq+select") c.select_top = 2;  // its candidates are in the checkpoint
    const fs::path full = FreshDir("critiq_stop_imit_full_" + method);
    const ImitationResult f = TrainImitation(c, full.string(), Quiet());
    ASSERT_GE(f.rows.size(), 4u);
    EXPECT_FALSE(fs::exists(full / "checkpoint.bin"));  // removed once the run completed
    // Inside iteration 3's rollouts: back to iteration 2's checkpoint.
    const fs::path cut = FreshDir("critiq_stop_imit_cut_" + method);
    const ImitationResult s = TrainImitation(c, cut.string(), StopAt(f.rows[2].env_steps + 5));
    ASSERT_TRUE(s.stopped) << method;
    EXPECT_TRUE(s.checkpointed);
    ASSERT_EQ(s.rows.size(), 3u);  // iterations 0..2
    EXPECT_TRUE(fs::exists(cut / "checkpoint.bin"));
    EXPECT_FALSE(fs::exists(cut / "final.json"));
    ClearStop();
    const ImitationResult r = TrainImitation(ImitationConfig(), cut.string(), Resume());
    EXPECT_FALSE(r.stopped);
    EXPECT_EQ(r.config.method, c.method);
    ExpectSameRun(cut, full, method);
    // CritiQ's weighs its labels (label_weight.npy; DAgger's does not).
    EXPECT_EQ(fs::exists(full / "dataset" / "label_weight.npy"), method != "dagger") << method;
    for (const char* f : {"student_obs.npy", "teacher_action.npy", "iteration.npy", "steps_to_go.npy", "label_weight.npy"}) {
      EXPECT_EQ(ReadAll(cut / "dataset" / f), ReadAll(full / "dataset" / f)) << method << " " << f;
    }
    // At an iteration boundary (the hook), then resumed.
    const fs::path hook = FreshDir("critiq_stop_imit_hook_" + method);
    RunOptions two = Quiet();
    two.stop_after_checkpoints = 2;
    ASSERT_TRUE(TrainImitation(c, hook.string(), two).stopped);
    TrainImitation(ImitationConfig(), hook.string(), Resume());
    ExpectSameRun(hook, full, method + " after 2 checkpoints");
  }
}

TEST_F(StopTest, ImitationStoppedBeforeItsFirstCheckpointHasNothingToResume) {
  const fs::path dir = FreshDir("critiq_stop_imit_early");
  const ImitationResult s = TrainImitation(CoinImitation("critiq"), dir.string(), StopAt(1));
  EXPECT_TRUE(s.stopped);
  EXPECT_FALSE(s.checkpointed);
  EXPECT_FALSE(fs::exists(dir / "checkpoint.bin"));
  ClearStop();
  try {
    TrainImitation(ImitationConfig(), dir.string(), Resume());
    ADD_FAILURE() << "resumed without a checkpoint";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no checkpoint to resume"), std::string::npos) << e.what();
  }
  // BC has no iterations, so no checkpoint either.
  const fs::path bc = FreshDir("critiq_stop_imit_bc");
  RunOptions every = Quiet();
  every.stop_after_checkpoints = 1;
  EXPECT_FALSE(TrainImitation(CoinImitation("bc"), bc.string(), every).stopped);
  EXPECT_FALSE(fs::exists(bc / "checkpoint.bin"));
}

// A new run over an earlier one's folder (--overwrite) never leaves that run's checkpoint to be
// resumed in its name, even when it stops before writing its own.
TEST_F(StopTest, NewRunRemovesAnEarlierRunsCheckpoint) {
  const fs::path dir = FreshDir("critiq_stop_stale");
  RunOptions one = Quiet();
  one.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainImitation(CoinImitation("critiq"), dir.string(), one).stopped);
  ASSERT_TRUE(fs::exists(dir / "checkpoint.bin"));
  EXPECT_FALSE(TrainImitation(CoinImitation("dagger"), dir.string(), StopAt(1)).checkpointed);
  EXPECT_FALSE(fs::exists(dir / "checkpoint.bin"));
  ClearStop();
  RunOptions first = Quiet();
  first.checkpoint_every_s = 0;
  first.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainRetry(CoinRetry("retry"), dir.string(), first).stopped);
  ASSERT_TRUE(fs::exists(dir / "checkpoint.bin"));
  RunOptions never = Quiet();
  never.checkpoint_every_s = -1;
  never.stop_after_checkpoints = 1;
  TrainRetry(CoinRetry("sac"), dir.string(), never);
  EXPECT_FALSE(fs::exists(dir / "checkpoint.bin"));
}

// The parent-death signal (SIGUSR1, set by the Ray backend) comes once per exiting thread of
// the dying parent: its repeats leave one stop request and the process alive, where a second
// SIGTERM would end it at once.
TEST_F(StopTest, RepeatedParentDeathSignalsAskOneStop) {
  InstallStopHandlers();
  std::raise(SIGUSR1);
  std::raise(SIGUSR1);
  std::raise(SIGUSR1);
  EXPECT_TRUE(StopRequested());
  EXPECT_EQ(StopSignal(), SIGUSR1);
}

TEST_F(StopTest, ImitationCheckpointIsRefusedWhenCorrupt) {
  const fs::path dir = FreshDir("critiq_stop_imit_corrupt");
  RunOptions one = Quiet();
  one.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainImitation(CoinImitation("critiq"), dir.string(), one).stopped);
  const std::string bytes = ReadAll(dir / "checkpoint.bin");
  auto refused = [&](const std::string& content, const std::string& needle) {
    std::ofstream(dir / "checkpoint.bin", std::ios::binary | std::ios::trunc) << content;
    try {
      TrainImitation(ImitationConfig(), dir.string(), Resume());
      ADD_FAILURE() << needle;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  refused(bytes.substr(0, bytes.size() / 2), "truncated");
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  refused(flipped, "checksum");
  refused(ReadAll(dir / "config.json"), "not a checkpoint");
  // A valid frame around a payload cut short: the state's own reader names the end.
  std::ofstream(dir / "checkpoint.bin", std::ios::binary | std::ios::trunc) << bytes;
  const std::string payload = ImitationCheckpointPayload(CheckpointPath(dir.string()));
  const Magic magic = {'C', 'R', 'Q', 'I', 'M', 'C', 'K', '\1'};
  WriteFramedFile(CheckpointPath(dir.string()), magic, kImitationCheckpointVersion, payload.substr(0, payload.size() - 100));
  try {
    TrainImitation(ImitationConfig(), dir.string(), Resume());
    ADD_FAILURE() << "a short payload was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("is corrupt"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace critiq
