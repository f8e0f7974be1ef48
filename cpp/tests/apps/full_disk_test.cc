// A checkpoint written to a full file system: one error line naming the file, a non-zero exit,
// no temporary file left, the previous checkpoint intact; once space is back the run resumes to
// the numbers of an uninterrupted run. The file system is a small tmpfs, so the test needs root
// (CI runs as root); elsewhere it is skipped and says why.
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "run/metrics.h"
#include "test_util.h"

namespace {

namespace fs = std::filesystem;
using critiq::testutil::FinalWithoutTimes;
using critiq::testutil::FreshDir;
using critiq::testutil::ReadAll;

struct CmdResult {
  int status;
  std::string out, err;
};

CmdResult Exec(const std::string& args, const fs::path& err_file) {
  const auto r = critiq::testutil::Shell(std::string(CRITIQ_BUILD_DIR) + "/" + args + " 2>" + err_file.string());
  return {r.status, r.output, ReadAll(err_file)};
}

uint64_t FreeBytes(const fs::path& dir) {
  struct statvfs s {};
  if (::statvfs(dir.c_str(), &s) != 0) return 0;
  return static_cast<uint64_t>(s.f_bavail) * s.f_frsize;
}

// A tmpfs of `megabytes` mounted on a fresh folder, unmounted at the end.
class SmallFileSystem {
 public:
  explicit SmallFileSystem(int megabytes)
      : dir_(FreshDir("critiq_full_disk_" + std::to_string(::getpid()))), megabytes_(megabytes) {
    const std::string opts = "size=" + std::to_string(megabytes) + "m";
    mounted_ = ::geteuid() == 0 && ::mount("tmpfs", dir_.c_str(), "tmpfs", 0, opts.c_str()) == 0;
    if (!mounted_) why_ = std::strerror(errno);
  }
  ~SmallFileSystem() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
    fs::remove_all(dir_);
  }
  bool mounted() const { return mounted_; }
  const std::string& why() const { return why_; }
  const fs::path& dir() const { return dir_; }

  // Fills the file system until `leave` bytes are free (up to a page).
  void FillLeaving(uint64_t leave) {
    const uint64_t free = FreeBytes(dir_);
    ASSERT_GT(free, leave);
    std::ofstream filler(dir_ / "filler", std::ios::binary);
    const std::string block(1 << 16, 'x');
    for (uint64_t left = free - leave; left > 0;) {
      const uint64_t k = std::min<uint64_t>(left, block.size());
      filler.write(block.data(), static_cast<std::streamsize>(k));
      left -= k;
    }
    filler.close();
    ASSERT_TRUE(filler.good());
  }
  void Unfill() { fs::remove(dir_ / "filler"); }
  // Remounts the file system read-only, or back to read-write.
  bool SetReadOnly(bool ro) {
    const std::string opts = "size=" + std::to_string(megabytes_) + "m";
    return ::mount("tmpfs", dir_.c_str(), "tmpfs", MS_REMOUNT | (ro ? MS_RDONLY : 0), opts.c_str()) == 0;
  }

 private:
  fs::path dir_;
  int megabytes_;
  bool mounted_ = false;
  std::string why_;
};

struct Learner {
  const char* name;
  std::string run;  // a short run's flags, without --out
};

class FullDiskTest : public ::testing::TestWithParam<Learner> {};

TEST_P(FullDiskTest, CheckpointFailsCleanlyAndTheRunResumesOnceSpaceIsBack) {
  const Learner& l = GetParam();
  SmallFileSystem small(16);
  if (!small.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (" << small.why() << "): needs root";
  const fs::path scratch = FreshDir(std::string("critiq_full_disk_ref_") + l.name);
  const fs::path err = scratch / "stderr.txt";

  // The numbers to reach: the same run, uninterrupted, on an ordinary disk.
  const CmdResult ref = Exec(l.run + " --out " + (scratch / "ref").string(), err);
  ASSERT_EQ(ref.status, 0) << ref.err;

  // One checkpoint on the small file system, then so little space that the next cannot fit (a
  // checkpoint is far larger than the rows and live file written before it).
  const fs::path run = small.dir() / "run";
  const std::string first = l.run + " --checkpoint-every-s 0 --stop-after-checkpoints 1 --out " + run.string();
  ASSERT_EQ(Exec(first, err).status, 0) << ReadAll(err);
  const std::string checkpoint = ReadAll(run / "checkpoint.bin");
  ASSERT_GT(checkpoint.size(), 64u << 10);
  small.FillLeaving(2 * fs::file_size(run / "live.bin") + (16 << 10));

  const CmdResult full = Exec(std::string(l.name) + " --resume " + run.string() + " --checkpoint-every-s 0 --quiet", err);
  EXPECT_NE(full.status, 0);
  EXPECT_EQ(full.err.rfind("error: ", 0), 0u) << full.err;
  EXPECT_NE(full.err.find("checkpoint.bin"), std::string::npos) << full.err;
  EXPECT_NE(full.err.find("No space left on device"), std::string::npos) << full.err;
  EXPECT_EQ(std::count(full.err.begin(), full.err.end(), '\n'), 1) << full.err;
  for (const auto& e : fs::directory_iterator(run)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
  }
  EXPECT_TRUE(ReadAll(run / "checkpoint.bin") == checkpoint) << "the previous checkpoint changed";

  small.Unfill();
  const CmdResult resumed = Exec(std::string(l.name) + " --resume " + run.string() + " --quiet", err);
  ASSERT_EQ(resumed.status, 0) << resumed.err;
  EXPECT_EQ(FinalWithoutTimes(run), FinalWithoutTimes(scratch / "ref"));
  EXPECT_TRUE(ReadAll(run / "policy.bin") == ReadAll(scratch / "ref" / "policy.bin"));
  fs::remove_all(scratch);
}

// Every writer of a run, one after another: a stopped run is copied onto the small file system
// with 0, 1, 2, ... pages left and resumed, until the resume finishes; then the same from an empty
// folder. Each attempt that runs out of space ends with one line naming the file it could not
// write and no temporary file; a checkpoint (the last good state) is untouched; with space back the
// same command finishes with the numbers of an uninterrupted run. The named files must include the
// writers of a run's start (config.json, metrics.csv, live.bin) and of its end (the dataset
// CritiQ's run keeps, policy.bin, final.json).
// Last, a read-only folder: one line, nothing changed, and the resume once it is writable again.
struct Writers {
  const char* name;
  std::string run;                     // a short run's flags, without --out
  std::vector<std::string> must_fail;  // files some attempt must name (a folder ends in '/')
};

class FullDiskWritersTest : public ::testing::TestWithParam<Writers> {};

// The file in a "cannot ... 'PATH': REASON" line, relative to `dir` (empty if none).
std::string NamedFile(const std::string& err, const fs::path& dir) {
  const size_t a = err.find('\''), b = err.find('\'', a + 1);
  if (a == std::string::npos || b == std::string::npos) return "";
  const std::string path = err.substr(a + 1, b - a - 1), prefix = dir.string() + "/";
  return path.rfind(prefix, 0) == 0 ? path.substr(prefix.size()) : path;
}

TEST_P(FullDiskWritersTest, EachWriterFailsCleanlyAndTheRunResumesOnceSpaceIsBack) {
  const Writers& w = GetParam();
  SmallFileSystem small(4);
  if (!small.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (" << small.why() << "): needs root";
  const fs::path scratch = FreshDir(std::string("critiq_full_disk_writers_") + w.name);
  const fs::path err = scratch / "stderr.txt";
  ASSERT_EQ(Exec(w.run + " --out " + (scratch / "ref").string(), err).status, 0) << ReadAll(err);
  const std::string stop = w.run + " --checkpoint-every-s 0 --stop-after-checkpoints 1 --out ";
  ASSERT_EQ(Exec(stop + (scratch / "stopped").string(), err).status, 0) << ReadAll(err);
  const std::string checkpoint = ReadAll(scratch / "stopped" / "checkpoint.bin");

  // From the stopped run (its --resume), then from nothing (the first command, run again).
  const fs::path run = small.dir() / "run";
  const std::string resume = std::string(w.name) + " --resume " + run.string() + " --checkpoint-every-s -1 --quiet";
  const std::string fresh = w.run + " --checkpoint-every-s -1 --out " + run.string();
  std::set<std::string> named;
  for (const bool from_stopped : {true, false}) {
    const std::string& cmd = from_stopped ? resume : fresh;
    bool finished = false;
    for (int pages = 0; pages < 200 && !finished; ++pages) {
      small.Unfill();
      fs::remove_all(run);
      if (from_stopped) fs::copy(scratch / "stopped", run, fs::copy_options::recursive);
      small.FillLeaving(static_cast<uint64_t>(pages) * 4096);
      const CmdResult r = Exec(cmd, err);
      if (r.status == 0) {
        finished = true;
        EXPECT_EQ(FinalWithoutTimes(run), FinalWithoutTimes(scratch / "ref")) << pages << " pages";
        break;
      }
      SCOPED_TRACE(std::string(from_stopped ? "resumed, " : "fresh, ") + std::to_string(pages) +
                   " pages left: " + r.err);
      EXPECT_EQ(r.status, 1);
      EXPECT_EQ(r.err.rfind("error: cannot ", 0), 0u);
      EXPECT_NE(r.err.find("No space left on device"), std::string::npos);
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1);
      for (const auto& e : fs::recursive_directory_iterator(run)) {
        EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
      }
      if (from_stopped) EXPECT_TRUE(ReadAll(run / "checkpoint.bin") == checkpoint) << "the checkpoint changed";
      std::string file = NamedFile(r.err, run);
      if (const size_t slash = file.find('/'); slash != std::string::npos) file = file.substr(0, slash + 1);
      if (!named.insert(file).second) continue;
      // The first failure at each writer: with space back, the same command finishes the run
      // with the reference's numbers.
      small.Unfill();
      const CmdResult again = Exec(cmd, err);
      ASSERT_EQ(again.status, 0) << again.err;
      EXPECT_EQ(FinalWithoutTimes(run), FinalWithoutTimes(scratch / "ref"));
      EXPECT_TRUE(ReadAll(run / "policy.bin") == ReadAll(scratch / "ref" / "policy.bin"));
    }
    EXPECT_TRUE(finished) << "the run never fitted";
  }
  std::string seen;
  for (const auto& f : named) seen += " " + f;
  std::printf("%s ran out of space at:%s\n", w.name, seen.c_str());
  for (const auto& f : w.must_fail) EXPECT_TRUE(named.count(f)) << f << " never failed; failed:" << seen;

  // A read-only folder: one line saying so, nothing changed; writable again, the resume finishes.
  small.Unfill();
  fs::remove_all(run);
  fs::copy(scratch / "stopped", run, fs::copy_options::recursive);
  ASSERT_TRUE(small.SetReadOnly(true)) << std::strerror(errno);
  const CmdResult ro = Exec(resume, err);
  ASSERT_TRUE(small.SetReadOnly(false)) << std::strerror(errno);
  EXPECT_EQ(ro.status, 1);
  EXPECT_EQ(ro.err.rfind("error: ", 0), 0u) << ro.err;
  EXPECT_NE(ro.err.find("Read-only file system"), std::string::npos) << ro.err;
  EXPECT_EQ(std::count(ro.err.begin(), ro.err.end(), '\n'), 1) << ro.err;
  EXPECT_TRUE(ReadAll(run / "checkpoint.bin") == checkpoint);
  const CmdResult rw = Exec(resume, err);
  ASSERT_EQ(rw.status, 0) << rw.err;
  EXPECT_EQ(FinalWithoutTimes(run), FinalWithoutTimes(scratch / "ref"));
  fs::remove_all(scratch);
}

INSTANTIATE_TEST_SUITE_P(
    Learners, FullDiskWritersTest,
    ::testing::Values(
        Writers{"retry_train", "retry_train --preset coin-small --method retry --hidden 64,64 --quiet",
                {"config.json", "metrics.csv", "live.bin", "policy.bin", "final.json"}},
        Writers{"critiq_train",
                "critiq_train --task coin --method critiq --seed 1 --demos 3 --iterations 3 --rollouts 3 "
                "--hidden 16,16 --bc-steps 100 --train-steps 50 --disc-steps 50 --val-episodes 4 --eval-episodes 5 "
                "--quiet",
                {"config.json", "metrics.csv", "live.bin", "dataset/", "policy.bin", "final.json"}}),
    [](const ::testing::TestParamInfo<Writers>& p) { return std::string(p.param.name); });

// metrics.csv on a full file system: the row that does not fit fails with one line naming the
// file; the rows before it stay readable.
TEST(FullDiskMetricsTest, ARowThatDoesNotFitFailsNamingTheFile) {
  SmallFileSystem small(1);
  if (!small.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (" << small.why() << "): needs root";
  struct Row {
    int64_t step = 0;
    double loss = 0;
  };
  const std::vector<critiq::Column<Row>> cols = {{"step", &Row::step}, {"loss", &Row::loss, "%.6g"}};
  const fs::path path = small.dir() / "metrics.csv";
  critiq::MetricsCsv<Row> csv(path.string(), &cols);
  small.FillLeaving(4096);
  std::string what;
  int64_t written = 0;
  try {
    for (Row r; r.step < 100000; ++r.step, ++written) {
      r.loss = 1.0 / (1 + r.step);
      csv.Write(r);
    }
  } catch (const std::runtime_error& e) {
    what = e.what();
  }
  EXPECT_EQ(what, "cannot write '" + path.string() + "': No space left on device");
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "step,loss");
  int64_t whole = 0;
  while (std::getline(in, line) && !in.eof()) {
    EXPECT_EQ(line, std::to_string(whole) + "," + [&] {
      char buf[32];
      std::snprintf(buf, sizeof buf, "%.6g", 1.0 / (1 + whole));
      return std::string(buf);
    }());
    ++whole;
  }
  EXPECT_GT(whole, 100);  // the rows before the full page are all there
  EXPECT_LE(whole, written);
}

// evaluate's writers on a full file system: the CSV trace, the .npy trace and final.json each fail
// with one line naming the file and leave no temporary file; a final.json written before stays
// whole; with space back the same command succeeds.
TEST(FullDiskEvaluateTest, EveryWriterFailsCleanlyAndWorksOnceSpaceIsBack) {
  SmallFileSystem small(4);
  if (!small.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (" << small.why() << "): needs root";
  const fs::path err = FreshDir("critiq_full_disk_evaluate") / "stderr.txt";
  const std::string eval = "evaluate --task coin --policy teacher --seed 3 --quiet ";
  // A final.json to keep: written while there is space.
  const fs::path out = small.dir() / "eval";
  ASSERT_EQ(Exec(eval + "--episodes 20 --out " + out.string(), err).status, 0) << ReadAll(err);
  const std::string before = ReadAll(out / "final.json");
  small.FillLeaving(0);
  struct Case {
    std::string args, file;
  };
  const Case cases[] = {
      {"--episodes 500 --trace-episodes 500 --trace " + (small.dir() / "trace.csv").string(), "trace.csv"},
      {"--episodes 500 --trace-episodes 500 --trace " + (small.dir() / "trace").string(), "trace/"},
      {"--episodes 20 --overwrite --out " + out.string(), "final.json"},
  };
  for (const Case& c : cases) {
    const CmdResult r = Exec(eval + c.args, err);
    EXPECT_EQ(r.status, 1) << c.args;
    EXPECT_EQ(r.err.rfind("error: cannot write '", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(c.file), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
  EXPECT_EQ(ReadAll(out / "final.json"), before);
  for (const auto& e : fs::recursive_directory_iterator(small.dir())) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
  }
  small.Unfill();
  fs::remove_all(small.dir() / "trace");
  for (const Case& c : cases) {
    const CmdResult r = Exec(eval + c.args + " --overwrite", err);
    EXPECT_EQ(r.status, 0) << c.args << ": " << r.err;
  }
  EXPECT_GT(fs::file_size(small.dir() / "trace.csv"), 10000u);
  EXPECT_TRUE(fs::exists(small.dir() / "trace" / "teacher_obs.npy"));
}

INSTANTIATE_TEST_SUITE_P(
    Learners, FullDiskTest,
    ::testing::Values(Learner{"retry_train", "retry_train --preset coin-small --method retry --quiet"},
                      Learner{"critiq_train", "critiq_train --task coin --method critiq --seed 1 --demos 3 "
                                              "--iterations 3 --rollouts 3 --bc-steps 100 --train-steps 50 "
                                              "--disc-steps 50 --val-episodes 4 --eval-episodes 5 --quiet"}),
    [](const ::testing::TestParamInfo<Learner>& p) { return std::string(p.param.name); });

}  // namespace
