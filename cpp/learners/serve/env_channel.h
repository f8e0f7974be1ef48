// The environment server's shared-memory file (build/env_server, python/analysis/envs.py): one
// client steps N environments of one task through a memory-mapped file, no copy and no parsing.
// Little-endian x86-64, fixed layout; the server writes the header once, before it says "ready".
//
//   offset  type        field
//   0       char[8]     magic "CRQENV\0\0"
//   8       uint32      version (1)
//   12      uint32      header bytes (4096): arrays start at or after it
//   16      uint32      number of environments N
//   20      uint32      action dim A
//   24      uint32      student observation dim S
//   28      uint32      teacher observation dim T
//   32      uint32      number of options K (0: none)
//   36      uint32      horizon (steps before truncation)
//   40      uint32      snapshot bytes B per environment
//   44      uint32      server's process id
//   48      uint32      request: the client adds 1 once a command is written (a futex word)
//   52      uint32      response: the server sets it to request once it is done (a futex word)
//   56      uint32      command (Command below)
//   60      uint32      status of the last command: 0 ok, 1 refused (the environments' state does
//                       not allow it), 2 a bad value (an action, context, snapshot); message at 256
//   64      uint32      evaluation horizon (the task's, at this option count)
//   68      uint32      threads stepping the environments
//   72      uint64      file bytes
//   80      char[32]    task name (NUL-padded)
//   112     uint64[16]  array offsets from the file's start, in the order of Array below
//   240     uint64      nanoseconds the server has spent running commands (not waiting)
//   248     uint64      commands answered
//   256     char[256]   error message of the last command (NUL-terminated)
//
// The arrays, each 64-byte aligned, one row per environment:
//   mask      uint8[N]       the environments a command applies to (1); with step, 2 resets the
//                            environment instead (next-step autoreset in one round trip)
//   seed      uint64[N]      reset: the episode seed, or the test seed (seed_mode 1)
//   episode   int32[N]       reset with seed_mode 1: the episode index (EpisodeSeed(seed, i),
//                            evaluate's episode i)
//   context   int32[N]       reset: the hidden context, -1 to draw it from the seed;
//                            after every command: the context
//   seed_mode uint8[N]       reset: 0 raw episode seed, 1 evaluate's (seed, episode)
//   action    float32[N][A]  step: the action; expert: the teacher's action, written back
//   student   float32[N][S]  after every command: the student's view
//   teacher   float32[N][T]  after every command: the teacher's view (context included)
//   reward    float64[N]     step: the reward (0 after reset and restore)
//   flags     uint8[N][8]    step: success, failure, diverged, truncated, collision, done (0
//                            after reset; restore: done as the snapshot says)
//   steps     int32[N]       after every command: steps into the episode
//   tried     uint8[N][K]    after every command: the student's memory flags
//   snapshot  uint8[N][B]    save: written; restore: read (layout: EncodeSnapshot)
//
// A command's round trip: the client writes its arguments and the command, adds 1 to request
// and wakes the request futex; the server runs it on the masked environments (its threads side
// by side), writes the results and the status, sets response = request and wakes the response
// futex. Each side spins a short while on the other's word before it sleeps on the futex (with a
// timeout: the server exits when its parent process is gone, the client checks that the server
// lives). x86-64 keeps stores in order, and the futex calls are full barriers: results are
// written before the response is.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace critiq {

constexpr char kEnvChannelMagic[8] = {'C', 'R', 'Q', 'E', 'N', 'V', '\0', '\0'};
constexpr uint32_t kEnvChannelVersion = 1;
constexpr uint32_t kEnvChannelHeaderBytes = 4096;

constexpr uint32_t kStatusOk = 0, kStatusRefused = 1, kStatusBadValue = 2;

enum class Command : uint32_t {
  kNone = 0,
  kReset = 1,    // masked envs: a new episode (seed, seed_mode, episode, context)
  kStep = 2,     // masked envs: one step with their actions (non-finite actions refused); mask 2: reset
  kExpert = 3,   // masked envs: the teacher's action for the current state, into action
  kSave = 4,     // masked envs: the whole episode state into snapshot
  kRestore = 5,  // masked envs: the state in snapshot
  kClose = 6,    // the server answers, then exits
};

// Header fields (byte offsets).
struct EnvChannelHeader {
  static constexpr size_t kMagic = 0, kVersion = 8, kHeaderBytes = 12, kNumEnvs = 16, kActionDim = 20,
                          kStudentDim = 24, kTeacherDim = 28, kOptions = 32, kHorizon = 36,
                          kSnapshotBytes = 40, kPid = 44, kRequest = 48, kResponse = 52, kCommand = 56,
                          kStatus = 60, kEvalHorizon = 64, kThreads = 68, kFileBytes = 72, kTask = 80,
                          kOffsets = 112, kBusyNs = 240, kAnswered = 248, kError = 256;
  static constexpr size_t kTaskBytes = 32, kErrorBytes = 256;
};

enum Array : int {
  kMask = 0, kSeed, kEpisode, kContext, kSeedMode, kAction, kStudent, kTeacher, kReward, kFlags, kSteps,
  kTried, kSnapshot, kNumArrays
};
constexpr int kFlagCount = 8;  // success, failure, diverged, truncated, collision, done, 2 unused

struct EnvChannelDims {
  uint32_t num_envs = 1, action_dim = 0, student_dim = 0, teacher_dim = 0, options = 0, snapshot_bytes = 0;
};

// The arrays' offsets and the file's size for these dims (what the header's table holds).
struct EnvChannelLayout {
  uint64_t offset[kNumArrays] = {};
  uint64_t file_bytes = 0;
};
EnvChannelLayout LayoutOf(const EnvChannelDims& d);

}  // namespace critiq
