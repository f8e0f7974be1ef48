// Run folders: atomic writes and the rule that nothing a previous run wrote is overwritten
// unless asked.
#pragma once

#include <cstdint>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "io/binary_io.h"
#include "io/files.h"

namespace critiq {

// How a run is driven, beside what it computes (never written into config.json: the results
// do not depend on it). Shared by both learners; the flags are in apps/cli.h.
struct RunOptions {
  int threads = 1;                  // worker threads, the calling one included
  bool progress = true;             // progress lines on stderr
  double checkpoint_every_s = 300;  // ReTRy: checkpoint at the first round end this long after
                                    // the last (0: every round; < 0: never). Imitation: after
                                    // every iteration (< 0: never)
  bool keep_checkpoint = false;     // keep checkpoint.bin after the run completes
  bool save_rounds = false;         // ReTRy: every round's actor as rounds/round_NNN.bin (a
                                    // student policy.bin, for evaluations across training)
  bool resume = false;              // continue from out_dir/checkpoint.bin (its config wins)
  int extend_rounds = 0;            // with resume: run to this many rounds of the checkpoint's
                                    // size instead (0: its own). The same numbers as a run
                                    // started with that budget; needs steps % rounds == 0 and
                                    // more rounds than the checkpoint has done.
  int stop_after_checkpoints = 0;   // test hook: return after writing this many (0: never)
  int64_t request_stop_at = 0;      // test hook: request a stop, as SIGTERM does, once this many
                                    // env steps are done (0: never)
  int64_t inject_nan_every = 0;     // test hook: every n-th update gets a NaN reward (0: never)
};
// Throws std::invalid_argument naming the bad field.
void Validate(const RunOptions& run);

// A progress line on stderr: "[task method seed S] " and the printf-formatted rest.
template <typename... Args>
void LogLine(const std::string& task, const char* method, uint64_t seed, const char* fmt, Args... args) {
  std::fprintf(stderr, "[%s %s seed %llu] ", task.c_str(), method, static_cast<unsigned long long>(seed));
  std::fprintf(stderr, fmt, args...);
  std::fprintf(stderr, "\n");
}

// DIR/checkpoint.bin (both learners').
std::string CheckpointPath(const std::string& out_dir);

// A new run's folder (--out): created if missing, a previous run's files refused unless
// `overwrite`. A folder that holds this very run (its config.json equal to `config`) with neither
// a checkpoint nor final.json ended before its first checkpoint (killed, or out of disk space):
// the same command starts it over, as a run is a function of its config. Returns true then.
bool PrepareRunDir(const std::string& dir, const nlohmann::json& config, bool overwrite);
// A reader of a checkpoint's payload whose errors read "checkpoint 'SOURCE' is corrupt: ...".
inline BinaryReader CheckpointPayloadReader(std::istream& in, const std::string& source) {
  return BinaryReader(in, "checkpoint '" + source + "' is corrupt: ");
}
// Both learners' checkpoint payloads start with the run's config.json: that config, read by
// `from_json`. A bad string, JSON or config is "checkpoint 'SOURCE' is corrupt: config: ...".
template <typename C>
C ConfigAtPayloadStart(const std::string& payload, const std::string& source, C (*from_json)(const nlohmann::json&)) {
  std::istringstream in(payload, std::ios::binary);
  BinaryReader r = CheckpointPayloadReader(in, source);
  try {
    return from_json(nlohmann::json::parse(r.GetString(1 << 20)));
  } catch (const std::exception& e) {
    r.Fail(std::string("config: ") + e.what());
  }
}
// A kill during a checkpoint leaves a temporary file beside it (the renamed checkpoint is
// whole): removes them.
void RemoveTemporaryCheckpoints(const std::string& out_dir);

// An exclusive lock on DIR/.lock (created; it holds the owner's pid) for the object's life. The
// system drops it when the process ends, however it ends, so a folder is never written by two
// runs at once (two sweeps, or a retried task beside its predecessor that is still writing its
// checkpoint). Throws std::runtime_error "'DIR' is in use by another run (pid N)".
class RunFolderLock {
 public:
  explicit RunFolderLock(const std::string& dir);
  ~RunFolderLock();
  RunFolderLock(const RunFolderLock&) = delete;
  RunFolderLock& operator=(const RunFolderLock&) = delete;

 private:
  int fd_ = -1;
};

}  // namespace critiq
