// One run skeleton for every learner, the role SB3's logger and callbacks play: the run folder's
// files (config.json, metrics.csv, live.bin, progress.json, checkpoint.bin, final.json,
// policy.bin), stop requests and the progress lines. A learner keeps its own state and makes its
// checkpoint's payload and its rows; the folder decides where they go and when a run stops.
//
// One way to stop: StopDue() says a stop was requested (a signal, stop_signal.h, or the test
// hook's env step count); the learner throws RunStopped from wherever it is, or a checkpoint
// phase does after the checkpoint the test hook counts, and the learner's train function catches
// it once, at its top.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/stop_signal.h"
#include "io/binary_io.h"
#include "io/files.h"
#include "io/live_file.h"
#include "policy/student.h"
#include "run/metrics.h"
#include "run/run_io.h"

namespace critiq {

// Thrown when a run stops early (StopDue, or the stop_after_checkpoints hook): what a resume
// needs is on disk, or the run restarts.
struct RunStopped {};

template <typename Row>
class RunFolder {
 public:
  // `dir` empty: a run without a folder (the tests'): nothing is written and no stop applies.
  // `live_rows`: the rows live.bin holds (the run's iterations or rounds).
  RunFolder(std::string dir, const RunOptions& run, std::string task, std::string method, uint64_t seed,
            const std::vector<Column<Row>>& columns, uint64_t live_rows)
      : dir_(std::move(dir)), run_(run), task_(std::move(task)), method_(std::move(method)), seed_(seed),
        columns_(columns), live_rows_(live_rows) {}
  // A run that ends by an exception leaves live.bin marked failed.
  ~RunFolder() {
    if (!done_) live_.SetState(LiveState::kFailed);
  }
  RunFolder(const RunFolder&) = delete;
  RunFolder& operator=(const RunFolder&) = delete;

  bool has_dir() const { return !dir_.empty(); }
  const std::string& dir() const { return dir_; }
  std::string checkpoint_path() const { return CheckpointPath(dir_); }

  // A new run: no earlier run's checkpoint (--overwrite) stays; config.json, metrics.csv's
  // header, live.bin.
  void Start(const nlohmann::json& config) {
    if (!has_dir()) return;
    std::filesystem::remove(checkpoint_path());
    WriteConfig(config);
    csv_ = MetricsCsv<Row>(dir_ + "/metrics.csv", &columns_);
    OpenLive({});
  }
  void WriteConfig(const nlohmann::json& config) const { WriteJsonAtomic(dir_ + "/config.json", config); }

  // A resumed run: metrics.csv rewritten with the checkpoint's rows, live.bin with them.
  void Resume(const std::vector<Row>& rows) {
    csv_ = MetricsCsv<Row>(dir_ + "/metrics.csv", &columns_);
    for (const Row& r : rows) csv_.Write(r);
    OpenLive(rows);
    last_checkpoint_ = Clock::now();
  }

  // A finished row: live.bin, metrics.csv and progress.json.
  void AddRow(const Row& row, const nlohmann::json& progress) {
    live_.AppendRow(RowValues(columns_, row));
    if (!csv_.is_open()) return;
    csv_.Write(row);
    WriteJsonAtomic(dir_ + "/progress.json", progress);
  }
  void SetCounters(const LiveCounters& lc) {
    if (live_.is_open()) live_.SetCounters(lc);
  }

  // Whether a stop was requested, in a run with a folder (the test hook asks for one once
  // `env_steps` reach request_stop_at).
  bool StopDue(int64_t env_steps) const {
    if (run_.request_stop_at > 0 && env_steps >= run_.request_stop_at) RequestStop();
    return StopRequested() && has_dir();
  }
  void ThrowIfStopDue(int64_t env_steps) const {
    if (StopDue(env_steps)) throw RunStopped{};
  }

  // checkpoint.bin (a framed file, binary_io.h).
  void WriteCheckpoint(const Magic& magic, uint32_t version, const std::string& payload) {
    WriteFramedFile(checkpoint_path(), magic, version, payload);
    last_checkpoint_ = Clock::now();
    ++checkpoints_;
  }
  double SinceCheckpoint() const { return Seconds(last_checkpoint_); }
  // The interval to the first checkpoint counts from here (so a new run's set-up, such as
  // ReTRy's initial bank, is not in it).
  void RestartCheckpointClock() { last_checkpoint_ = Clock::now(); }
  // After a checkpoint: a stop was requested, or the test hook's count of checkpoints is reached.
  void ThrowIfStopAfterCheckpoint() const {
    if (StopRequested() || (run_.stop_after_checkpoints > 0 && checkpoints_ >= run_.stop_after_checkpoints)) {
      throw RunStopped{};
    }
  }
  bool has_checkpoint() const { return has_dir() && std::filesystem::exists(checkpoint_path()); }

  // A stopped run: live.bin says so (the checkpoint, if any, continues it).
  void MarkStopped() {
    live_.SetState(LiveState::kStopped);
    done_ = true;
  }

  // A finished run: policy.bin, then final.json (its presence says the run finished) and
  // progress.json; live.bin marked finished; the checkpoint removed unless kept.
  void Finish(const StudentNet& student, const nlohmann::json& final) {
    if (!has_dir()) return;
    SaveStudent(dir_ + "/policy.bin", student);
    WriteJsonAtomic(dir_ + "/final.json", final);
    WriteJsonAtomic(dir_ + "/progress.json", {{"fraction", 1.0}, {"done", true}});
    live_.SetState(LiveState::kFinished);
    done_ = true;
    if (!run_.keep_checkpoint) {
      std::error_code ec;
      std::filesystem::remove(checkpoint_path(), ec);
    }
  }

  // A progress line on stderr (RunOptions::progress): "[task method seed S] ...".
  template <typename... Args>
  void Log(const char* fmt, Args... args) const {
    if (run_.progress) LogLine(task_, method_.c_str(), seed_, fmt, args...);
  }
  // For an error's message: where a resume would continue from ("" without a folder).
  std::string ResumeHint() const {
    return has_dir() ? "; the last checkpoint in '" + dir_ + "' can be resumed with --resume" : "";
  }

  const RunOptions& options() const { return run_; }
  int checkpoints() const { return checkpoints_; }

 private:
  using Clock = std::chrono::steady_clock;
  static double Seconds(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

  // live.bin with `rows` (a resumed run's so far).
  void OpenLive(const std::vector<Row>& rows) {
    live_ = LiveFile(dir_ + "/live.bin", ColumnNames(columns_), live_rows_);
    for (const Row& r : rows) live_.AppendRow(RowValues(columns_, r));
  }

  const std::string dir_;
  const RunOptions run_;
  const std::string task_, method_;
  const uint64_t seed_;
  const std::vector<Column<Row>>& columns_;
  const uint64_t live_rows_;
  MetricsCsv<Row> csv_;
  LiveFile live_;  // DIR/live.bin (live_file.h)
  bool done_ = false;
  int checkpoints_ = 0;
  Clock::time_point last_checkpoint_ = Clock::now();
};

}  // namespace critiq
