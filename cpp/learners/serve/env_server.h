// The environment server behind build/env_server: N environments of one task and their scripted
// teacher, driven by one client through the shared-memory file env_channel.h describes.
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/worker_pool.h"
#include "env.h"
#include "serve/env_channel.h"
#include "teacher.h"

namespace critiq {

struct EnvServerOptions {
  std::string task;
  int options = 0;        // 0: the task's default
  int horizon = 0;        // 0: the task's training horizon, -1: its evaluation horizon
  int num_envs = 1;
  int threads = 1;        // threads stepping the environments (results do not depend on it)
  std::string file;       // the shared-memory file to create (it must not exist)
  std::string models;     // models directory ("" = the default)
  std::string teacher;    // the expert: a learned teacher's policy.bin ("" = the scripted one)
  int spin_us = 50;       // how long to spin on the request word before sleeping on its futex
  pid_t parent = 0;       // exit once this process is gone (0: the parent process at start)
};

// The snapshot's bytes: uint32 tag "CRQS", uint32 simulator values M, int32 context, int32 steps,
// uint32 done, uint32 options K, float64[M] simulator arrays, uint8[K] tried flags.
size_t SnapshotBytes(size_t sim_values, int options);
void EncodeSnapshot(const EnvSnapshot& s, int options, unsigned char* out);
// Throws std::runtime_error naming what does not fit (another task, option count or garbage).
void DecodeSnapshot(const unsigned char* in, size_t sim_values, int options, EnvSnapshot* s);

class EnvServer {
 public:
  // Builds the environments and creates, sizes and maps the file, header written. Throws
  // one-line errors (unknown task, bad option count, the file exists, no space).
  explicit EnvServer(const EnvServerOptions& options);
  ~EnvServer();  // unmaps and removes the file
  EnvServer(const EnvServer&) = delete;
  EnvServer& operator=(const EnvServer&) = delete;

  // Answers commands until kClose, a stop signal (StopRequested) or the parent's exit. Returns
  // the number of commands answered.
  int64_t Serve();
  // One command as Serve runs it (tests): the masked environments' results, status and error
  // message in the file; does not touch request or response.
  void Execute(Command c);

  const EnvChannelDims& dims() const { return dims_; }
  unsigned char* base() const { return base_; }

 private:
  template <typename T>
  T* Array(int a) const {
    return reinterpret_cast<T*>(base_ + layout_.offset[a]);
  }
  // Throws on a refused command, before any environment changed: std::invalid_argument for a
  // bad value (status kStatusBadValue), else std::runtime_error (kStatusRefused).
  void Run(Command c);
  void CheckReset(int i) const;  // env i's reset arguments
  void WriteViews(int i);
  void SetError(uint32_t status, const std::string& message);

  EnvServerOptions opt_;
  std::vector<std::unique_ptr<Env>> envs_;
  std::unique_ptr<Teacher> teacher_;
  std::vector<EnvSnapshot> snaps_;
  std::vector<StudentObs> sobs_;
  std::vector<TeacherObs> tobs_;
  std::vector<int> active_;  // masked environments of the command being run
  size_t sim_values_ = 0;
  bool parent_is_ppid_ = true;
  EnvChannelDims dims_;
  EnvChannelLayout layout_;
  WorkerPool pool_;
  unsigned char* base_ = nullptr;
};

}  // namespace critiq
