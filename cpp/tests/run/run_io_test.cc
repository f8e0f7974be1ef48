// Run folders: atomic writes, nothing overwritten unless asked, final.json's shared fields, and
// execution options refused by name.
#include "run/run_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "eval/evaluation.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

using testutil::FreshDir;
using testutil::ReadAll;

TEST(RunIo, PrepareOutDirCreatesParentsAndRefusesExistingFiles) {
  const fs::path d = FreshDir("critiq_run_io_test") / "a" / "b";
  PrepareOutDir(d.string(), {"final.json"}, false);
  ASSERT_TRUE(fs::is_directory(d));
  WriteFileAtomic((d / "final.json").string(), "keep me");
  try {
    PrepareOutDir(d.string(), {"metrics.csv", "final.json"}, false);
    FAIL() << "expected a refusal";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("final.json"), std::string::npos) << e.what();
  }
  EXPECT_EQ(ReadAll(d / "final.json"), "keep me");  // nothing touched
  PrepareOutDir(d.string(), {"final.json"}, true);   // --overwrite: allowed
  EXPECT_THROW(PrepareOutDir("/proc/critiq_cannot_exist", {}, false), std::runtime_error);
}

// A folder holding this very run, ended before its first checkpoint, starts over; anything else
// a previous run left is refused.
TEST(RunIo, PrepareRunDirStartsOverOnlyTheSameRunWithNothingToResume) {
  const fs::path d = FreshDir("critiq_run_io_same_run");
  const nlohmann::json config = {{"task", "coin"}, {"seed", 1}, {"lr", 3e-4}};
  EXPECT_FALSE(PrepareRunDir(d.string(), config, false));  // empty: a new run
  WriteJsonAtomic((d / "config.json").string(), config);
  WriteFileAtomic((d / "metrics.csv").string(), "step\n1\n");
  EXPECT_TRUE(PrepareRunDir(d.string(), config, false));
  nlohmann::json other = config;
  other["seed"] = 2;
  EXPECT_THROW(PrepareRunDir(d.string(), other, false), std::runtime_error);
  EXPECT_TRUE(PrepareRunDir(d.string(), other, true) == false);  // --overwrite: allowed, not "the same run"
  for (const char* kept : {"checkpoint.bin", "final.json"}) {  // something to resume, or a finished run
    WriteFileAtomic((d / kept).string(), "x");
    EXPECT_THROW(PrepareRunDir(d.string(), config, false), std::runtime_error) << kept;
    fs::remove(d / kept);
  }
  WriteFileAtomic((d / "config.json").string(), "{\"task\": ");  // damaged: not this run's
  EXPECT_THROW(PrepareRunDir(d.string(), config, false), std::runtime_error);
  EXPECT_EQ(ReadAll(d / "metrics.csv"), "step\n1\n");  // refusals touch nothing
}

TEST(RunIo, AtomicWritesLeaveNoTemporaryBehind) {
  const fs::path d = FreshDir("critiq_run_io_atomic");
  fs::create_directories(d);
  WriteJsonAtomic((d / "x.json").string(), nlohmann::json{{"a", 1}});
  WriteJsonAtomic((d / "x.json").string(), nlohmann::json{{"a", 2}});
  EXPECT_EQ(nlohmann::json::parse(ReadAll(d / "x.json"))["a"], 2);
  int files = 0;
  for (const auto& e : fs::directory_iterator(d)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
  EXPECT_THROW(WriteFileAtomic((d / "missing" / "x.json").string(), "x"), std::runtime_error);
}

TEST(RunIo, FinalJsonCarriesTheRunAndItsTestEvaluation) {
  EvalResult r;
  r.episodes = 100;
  r.success_rate = 0.97;
  r.exploration_level = 3;
  const nlohmann::json with = FinalJson("drawer", "critiq", 2, 12345, 3, r);
  EXPECT_EQ(with["task"], "drawer");
  EXPECT_EQ(with["policy"], "critiq");
  EXPECT_EQ(with["seed"], 2);
  EXPECT_EQ(with["eval_seed"], 12345);
  EXPECT_EQ(with["options"], 3);
  EXPECT_DOUBLE_EQ(with["success_rate"].get<double>(), 0.97);
  EXPECT_EQ(with["exploration_level"], 3);
  EXPECT_FALSE(FinalJson("drawer", "teacher", 7, std::nullopt, 3, r).contains("eval_seed"));
}

TEST(RunIo, BadRunOptionsAreRefusedByName) {
  RunOptions ok;
  EXPECT_NO_THROW(Validate(ok));
  RunOptions bad = ok;
  bad.threads = 0;
  try {
    Validate(bad);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("threads"), std::string::npos) << e.what();
  }
}

TEST(RunIo, RunFolderLockKeepsASecondRunOut) {
  const fs::path d = FreshDir("critiq_run_io_lock");
  {
    RunFolderLock first(d.string());
    try {
      RunFolderLock second(d.string());
      ADD_FAILURE() << "two locks on one folder";
    } catch (const std::runtime_error& e) {
      const std::string want = "'" + d.string() + "' is in use by another run (pid " + std::to_string(::getpid()) + ")";
      EXPECT_EQ(e.what(), want);
    }
  }
  EXPECT_NO_THROW(RunFolderLock again(d.string()));  // released with the first
  EXPECT_THROW(RunFolderLock missing((d / "missing").string()), std::runtime_error);
}

}  // namespace
}  // namespace critiq
