// The run skeleton: a new run's files, rows as they come, a finished run's files and its
// checkpoint removed, a stop request thrown as RunStopped only in a run with a folder.
#include "run/run_folder.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "core/stop_signal.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

struct Row {
  int step = 0;
  double value = 0.0;
};
const std::vector<Column<Row>>& Columns() {
  static const std::vector<Column<Row>> kColumns = {{"step", &Row::step}, {"loss/value", &Row::value, "%.2f"}};
  return kColumns;
}

StudentNet TinyStudent() {
  Rng rng(1);
  StudentNet s;
  s.task = "coin";
  s.num_options = 3;
  s.net = Mlp({4, 3, 2}, Activation::kRelu, Activation::kTanh, rng);
  s.norm = Normalizer::Identity(4);
  return s;
}

TEST(RunFolder, WritesARunsFilesAndRemovesItsCheckpointWhenItFinishes) {
  const fs::path dir = testutil::FreshDir("critiq_run_folder_test");
  RunOptions run;
  run.progress = false;
  {
    RunFolder<Row> f(dir.string(), run, "coin", "bc", 0, Columns(), 4);
    f.Start({{"version", 1}});
    f.AddRow({1, 0.5}, {{"fraction", 0.5}});
    f.AddRow({2, 0.25}, {{"fraction", 1.0}});
    f.WriteCheckpoint({'T', 'E', 'S', 'T', 'C', 'K', 'P', '\1'}, 1, "payload");
    EXPECT_TRUE(f.has_checkpoint());
    EXPECT_EQ(f.checkpoints(), 1);
    f.Finish(TinyStudent(), {{"success_rate", 1.0}});
  }
  EXPECT_EQ(testutil::ReadAll(dir / "metrics.csv"), "step,loss/value\n1,0.50\n2,0.25\n");
  EXPECT_TRUE(fs::exists(dir / "config.json"));
  EXPECT_TRUE(fs::exists(dir / "policy.bin"));
  EXPECT_TRUE(fs::exists(dir / "final.json"));
  EXPECT_FALSE(fs::exists(dir / "checkpoint.bin"));
  EXPECT_NE(testutil::ReadAll(dir / "progress.json").find("\"done\": true"), std::string::npos);
}

TEST(RunFolder, AStopRequestIsThrownOnlyInARunWithAFolder) {
  const fs::path dir = testutil::FreshDir("critiq_run_folder_stop");
  RunOptions run;
  run.progress = false;
  run.request_stop_at = 10;
  RunFolder<Row> none("", run, "coin", "bc", 0, Columns(), 4);
  RunFolder<Row> folder(dir.string(), run, "coin", "bc", 0, Columns(), 4);
  EXPECT_NO_THROW(folder.ThrowIfStopDue(9));
  EXPECT_NO_THROW(none.ThrowIfStopDue(10));  // asks for the stop, but has no folder to keep it
  EXPECT_THROW(folder.ThrowIfStopDue(10), RunStopped);
  ClearStop();
}

}  // namespace
}  // namespace critiq
