#include "serve/env_server.h"

#include <fcntl.h>
#include <linux/futex.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <immintrin.h>
#include <stdexcept>

#include "core/stop_signal.h"
#include "eval/evaluation.h"
#include "policy/learned_teacher.h"
#include "tasks.h"

namespace critiq {
namespace {

constexpr uint32_t kSnapshotTag = 0x53515243;  // "CRQS"
constexpr size_t kSnapshotHead = 24;

std::atomic<uint32_t>* Word(unsigned char* base, size_t offset) {
  return reinterpret_cast<std::atomic<uint32_t>*>(base + offset);
}

// Shared (not process-private) futexes: the word lives in a file mapped by two processes.
void FutexWake(std::atomic<uint32_t>* word) {
  ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), FUTEX_WAKE, 1, nullptr, nullptr, 0);
}
void FutexWait(std::atomic<uint32_t>* word, uint32_t value, long timeout_ns) {
  timespec ts{timeout_ns / 1000000000L, timeout_ns % 1000000000L};
  ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), FUTEX_WAIT, value, &ts, nullptr, 0);
}

template <typename T>
void Put(unsigned char* p, T v) {
  std::memcpy(p, &v, sizeof v);
}
template <typename T>
T Get(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

uint64_t Align64(uint64_t x) { return (x + 63) & ~uint64_t{63}; }

}  // namespace

EnvChannelLayout LayoutOf(const EnvChannelDims& d) {
  const uint64_t n = d.num_envs;
  const uint64_t bytes[kNumArrays] = {
      n,                          // mask
      8 * n,                      // seed
      4 * n,                      // episode
      4 * n,                      // context
      n,                          // seed_mode
      4 * n * d.action_dim,       // action
      4 * n * d.student_dim,      // student
      4 * n * d.teacher_dim,      // teacher
      8 * n,                      // reward
      n * kFlagCount,             // flags
      4 * n,                      // steps
      n * d.options,              // tried
      n * d.snapshot_bytes,       // snapshot
  };
  EnvChannelLayout l;
  uint64_t at = kEnvChannelHeaderBytes;
  for (int a = 0; a < kNumArrays; ++a) {
    l.offset[a] = at;
    at = Align64(at + bytes[a]);
  }
  l.file_bytes = at;
  return l;
}

size_t SnapshotBytes(size_t sim_values, int options) { return kSnapshotHead + 8 * sim_values + options; }

void EncodeSnapshot(const EnvSnapshot& s, int options, unsigned char* out) {
  Put<uint32_t>(out, kSnapshotTag);
  Put<uint32_t>(out + 4, static_cast<uint32_t>(s.sim.size()));
  Put<int32_t>(out + 8, s.context);
  Put<int32_t>(out + 12, s.steps);
  Put<uint32_t>(out + 16, s.done ? 1 : 0);
  Put<uint32_t>(out + 20, static_cast<uint32_t>(options));
  std::memcpy(out + kSnapshotHead, s.sim.data(), 8 * s.sim.size());
  std::memcpy(out + kSnapshotHead + 8 * s.sim.size(), s.tried.data(), options);
}

void DecodeSnapshot(const unsigned char* in, size_t sim_values, int options, EnvSnapshot* s) {
  if (Get<uint32_t>(in) != kSnapshotTag) throw std::invalid_argument("not a snapshot of this server (bad tag)");
  const uint32_t m = Get<uint32_t>(in + 4), k = Get<uint32_t>(in + 20), done = Get<uint32_t>(in + 16);
  const int32_t context = Get<int32_t>(in + 8), steps = Get<int32_t>(in + 12);
  if (m != sim_values || k != static_cast<uint32_t>(options)) {
    throw std::invalid_argument("snapshot of another task or option count (" + std::to_string(m) + " simulator values, " +
                             std::to_string(k) + " options; this server has " + std::to_string(sim_values) + " and " +
                             std::to_string(options) + ")");
  }
  if (done > 1 || steps < 0 || (options > 0 && (context < 0 || context >= options)) || (options == 0 && context != 0)) {
    throw std::invalid_argument("malformed snapshot (context " + std::to_string(context) + ", steps " +
                             std::to_string(steps) + ")");
  }
  s->sim.resize(m);
  std::memcpy(s->sim.data(), in + kSnapshotHead, 8 * m);
  s->tried.assign(in + kSnapshotHead + 8 * m, in + kSnapshotHead + 8 * m + k);
  for (uint8_t t : s->tried) {
    if (t > 1) throw std::invalid_argument("malformed snapshot (a tried flag is " + std::to_string(t) + ")");
  }
  s->context = context;
  s->steps = steps;
  s->done = done != 0;
}

EnvServer::EnvServer(const EnvServerOptions& o) : opt_(o), pool_(std::max(1, std::min(o.threads, o.num_envs))) {
  if (o.num_envs < 1 || o.num_envs > 4096) throw std::runtime_error("--num-envs must be in 1..4096");
  if (o.file.empty()) throw std::runtime_error("--file is required");
  parent_is_ppid_ = opt_.parent == 0 || opt_.parent == ::getppid();
  if (opt_.parent == 0) opt_.parent = ::getppid();
  EnvOptions eo;
  eo.options = o.options;
  if (o.horizon < -1) throw std::runtime_error("--horizon must be -1 (the evaluation horizon), 0 or a step count");
  eo.horizon = std::max(o.horizon, 0);
  eo.models_dir = o.models;
  for (int i = 0; i < o.num_envs; ++i) {
    envs_.push_back(MakeEnv(o.task, eo));
    if (o.horizon == -1) envs_.back()->set_horizon(envs_.back()->eval_horizon());
  }
  Env& e = *envs_[0];
  teacher_ = MakeRunTeacher(o.teacher, o.task, e);
  snaps_.resize(o.num_envs);
  sobs_.resize(o.num_envs);
  tobs_.resize(o.num_envs);
  e.Reset(0);
  e.Save(&snaps_[0]);
  sim_values_ = snaps_[0].sim.size();
  dims_.num_envs = o.num_envs;
  dims_.action_dim = e.action_dim();
  dims_.student_dim = e.student_obs_dim();
  dims_.teacher_dim = e.teacher_obs_dim();
  dims_.options = e.num_options();
  dims_.snapshot_bytes = static_cast<uint32_t>(SnapshotBytes(sim_values_, e.num_options()));
  layout_ = LayoutOf(dims_);

  const int fd = ::open(o.file.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw std::runtime_error("cannot create '" + o.file + "': " + std::strerror(errno));
  auto fail = [&](const char* what, int err) {
    ::close(fd);
    ::unlink(o.file.c_str());
    throw std::runtime_error(std::string("cannot ") + what + " '" + o.file + "': " + std::strerror(err));
  };
  // Pages allocated up front: a full /dev/shm fails here, not with SIGBUS mid-step.
  if (const int err = ::posix_fallocate(fd, 0, static_cast<off_t>(layout_.file_bytes)); err != 0) fail("allocate", err);
  void* p = ::mmap(nullptr, layout_.file_bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (p == MAP_FAILED) fail("map", errno);
  ::close(fd);
  base_ = static_cast<unsigned char*>(p);
  Put<uint32_t>(base_ + EnvChannelHeader::kVersion, kEnvChannelVersion);
  Put<uint32_t>(base_ + EnvChannelHeader::kHeaderBytes, kEnvChannelHeaderBytes);
  Put<uint32_t>(base_ + EnvChannelHeader::kNumEnvs, dims_.num_envs);
  Put<uint32_t>(base_ + EnvChannelHeader::kActionDim, dims_.action_dim);
  Put<uint32_t>(base_ + EnvChannelHeader::kStudentDim, dims_.student_dim);
  Put<uint32_t>(base_ + EnvChannelHeader::kTeacherDim, dims_.teacher_dim);
  Put<uint32_t>(base_ + EnvChannelHeader::kOptions, dims_.options);
  Put<uint32_t>(base_ + EnvChannelHeader::kHorizon, static_cast<uint32_t>(e.horizon()));
  Put<uint32_t>(base_ + EnvChannelHeader::kSnapshotBytes, dims_.snapshot_bytes);
  Put<uint32_t>(base_ + EnvChannelHeader::kPid, static_cast<uint32_t>(::getpid()));
  Put<uint32_t>(base_ + EnvChannelHeader::kEvalHorizon, static_cast<uint32_t>(e.eval_horizon()));
  Put<uint32_t>(base_ + EnvChannelHeader::kThreads, static_cast<uint32_t>(pool_.threads()));
  Put<uint64_t>(base_ + EnvChannelHeader::kFileBytes, layout_.file_bytes);
  std::strncpy(reinterpret_cast<char*>(base_ + EnvChannelHeader::kTask), e.name(), EnvChannelHeader::kTaskBytes - 1);
  for (int a = 0; a < kNumArrays; ++a) Put<uint64_t>(base_ + EnvChannelHeader::kOffsets + 8 * a, layout_.offset[a]);
  // Every environment starts as a fresh episode of seed i (clients reset before they step).
  for (int i = 0; i < o.num_envs; ++i) {
    envs_[i]->Reset(static_cast<uint64_t>(i));
    Array<int32_t>(kContext)[i] = envs_[i]->context();
    WriteViews(i);
  }
  std::atomic_thread_fence(std::memory_order_seq_cst);
  std::memcpy(base_ + EnvChannelHeader::kMagic, kEnvChannelMagic, 8);  // last: the header is whole
}

EnvServer::~EnvServer() {
  if (base_) ::munmap(base_, layout_.file_bytes);
  ::unlink(opt_.file.c_str());
}

void EnvServer::WriteViews(int i) {
  Env& e = *envs_[i];
  e.StudentObservation(&sobs_[i]);
  e.TeacherObservation(&tobs_[i]);
  std::memcpy(Array<float>(kStudent) + size_t(i) * dims_.student_dim, sobs_[i].x.data(), 4 * dims_.student_dim);
  std::memcpy(Array<float>(kTeacher) + size_t(i) * dims_.teacher_dim, tobs_[i].x.data(), 4 * dims_.teacher_dim);
  Array<int32_t>(kContext)[i] = e.context();
  Array<int32_t>(kSteps)[i] = e.steps();
  std::memcpy(Array<uint8_t>(kTried) + size_t(i) * dims_.options, e.tried().data(), dims_.options);
}

void EnvServer::SetError(uint32_t status, const std::string& message) {
  Put<uint32_t>(base_ + EnvChannelHeader::kStatus, status);
  char* out = reinterpret_cast<char*>(base_ + EnvChannelHeader::kError);
  std::memset(out, 0, EnvChannelHeader::kErrorBytes);
  std::strncpy(out, message.c_str(), EnvChannelHeader::kErrorBytes - 1);
}

void EnvServer::Execute(Command c) {
  Put<uint32_t>(base_ + EnvChannelHeader::kStatus, 0);
  base_[EnvChannelHeader::kError] = 0;
  try {
    Run(c);
  } catch (const std::invalid_argument& e) {
    SetError(kStatusBadValue, e.what());
  } catch (const std::exception& e) {
    SetError(kStatusRefused, e.what());
  }
}

void EnvServer::CheckReset(int i) const {
  const int ctx = Array<int32_t>(kContext)[i];
  const int n = std::max(envs_[i]->num_options(), 1);
  if (ctx < -1 || ctx >= n) {
    throw std::invalid_argument("env " + std::to_string(i) + ": context " + std::to_string(ctx) + " is not in -1.." +
                                std::to_string(n - 1));
  }
  if (Array<uint8_t>(kSeedMode)[i] > 1) {
    throw std::invalid_argument("env " + std::to_string(i) + ": seed mode must be 0 or 1");
  }
}

void EnvServer::Run(Command c) {
  const uint8_t* mask = Array<uint8_t>(kMask);
  active_.clear();
  for (int i = 0; i < opt_.num_envs; ++i) {
    if (mask[i] > 2 || (mask[i] == 2 && c != Command::kStep)) {
      throw std::invalid_argument("env " + std::to_string(i) + ": mask " + std::to_string(mask[i]) +
                                  " (0 or 1; 2 only with step)");
    }
    if (mask[i]) active_.push_back(i);
  }
  // Every check first: a refused command changes no environment.
  for (int i : active_) {
    const std::string env = "env " + std::to_string(i) + ": ";
    switch (c) {
      case Command::kReset:
        CheckReset(i);
        break;
      case Command::kStep: {
        if (mask[i] == 2) {
          CheckReset(i);
          break;
        }
        if (envs_[i]->done()) throw std::runtime_error(env + "step after the episode ended (reset it first)");
        const float* a = Array<float>(kAction) + size_t(i) * dims_.action_dim;
        for (uint32_t j = 0; j < dims_.action_dim; ++j) {
          if (!std::isfinite(a[j])) {
            throw std::invalid_argument(env + "action[" + std::to_string(j) + "] is " +
                                        (std::isnan(a[j]) ? "nan" : "infinite") + " (actions must be finite)");
          }
        }
        break;
      }
      case Command::kRestore:
        try {
          DecodeSnapshot(Array<uint8_t>(kSnapshot) + size_t(i) * dims_.snapshot_bytes, sim_values_, dims_.options,
                         &snaps_[i]);
        } catch (const std::invalid_argument& e) {
          throw std::invalid_argument(env + e.what());
        }
        break;
      case Command::kExpert:
      case Command::kSave:
      case Command::kClose:
        break;
      default:
        throw std::invalid_argument("unknown command " + std::to_string(static_cast<uint32_t>(c)));
    }
  }
  auto work = [&](int k, int /*slot*/) {
    const int i = active_[k];
    Env& e = *envs_[i];
    uint8_t* flags = Array<uint8_t>(kFlags) + size_t(i) * kFlagCount;
    if (c == Command::kReset || (c == Command::kStep && mask[i] == 2)) {
      const uint64_t seed = Array<uint64_t>(kSeed)[i];
      const uint64_t s = Array<uint8_t>(kSeedMode)[i] ? EpisodeSeed(seed, Array<int32_t>(kEpisode)[i]) : seed;
      const int ctx = Array<int32_t>(kContext)[i];
      if (ctx < 0) {
        e.Reset(s);
      } else {
        e.ResetWithContext(s, ctx);
      }
      Array<double>(kReward)[i] = 0.0;
      std::memset(flags, 0, kFlagCount);
    } else if (c == Command::kStep) {
      const StepResult r = e.Step(Array<float>(kAction) + size_t(i) * dims_.action_dim);
      Array<double>(kReward)[i] = r.reward;
      flags[0] = r.success, flags[1] = r.failure, flags[2] = r.diverged, flags[3] = r.truncated;
      flags[4] = r.collision, flags[5] = r.done();
    } else if (c == Command::kExpert) {
      teacher_->Act(tobs_[i], Array<float>(kAction) + size_t(i) * dims_.action_dim);
      return;  // the views are unchanged
    } else if (c == Command::kSave) {
      e.Save(&snaps_[i]);
      EncodeSnapshot(snaps_[i], dims_.options, Array<uint8_t>(kSnapshot) + size_t(i) * dims_.snapshot_bytes);
      return;
    } else if (c == Command::kRestore) {
      e.Restore(snaps_[i]);
      Array<double>(kReward)[i] = 0.0;
      std::memset(flags, 0, kFlagCount);
      flags[5] = e.done();
    } else {
      return;
    }
    WriteViews(i);
  };
  if (c != Command::kClose) pool_.Run(static_cast<int>(active_.size()), work);
}

int64_t EnvServer::Serve() {
  std::atomic<uint32_t>* request = Word(base_, EnvChannelHeader::kRequest);
  std::atomic<uint32_t>* response = Word(base_, EnvChannelHeader::kResponse);
  // The last request answered: one sent before Serve started is answered at once.
  uint32_t last = response->load(std::memory_order_acquire);
  int64_t answered = 0;
  for (;;) {
    // A short spin (a client that steps in a loop sends its next command within it), then sleep
    // on the futex, waking every 100 ms to see whether the client's process is still there.
    uint32_t now = request->load(std::memory_order_acquire);
    if (now == last) {
      const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(opt_.spin_us);
      do {
        _mm_pause();
        now = request->load(std::memory_order_acquire);
      } while (now == last && std::chrono::steady_clock::now() < until);
    }
    while (now == last) {
      if (StopRequested() || (parent_is_ppid_ && ::getppid() != opt_.parent) ||
          (::kill(opt_.parent, 0) != 0 && errno == ESRCH)) {
        return answered;
      }
      FutexWait(request, last, 100'000'000L);
      now = request->load(std::memory_order_acquire);
    }
    last = now;
    const auto c = static_cast<Command>(Get<uint32_t>(base_ + EnvChannelHeader::kCommand));
    const auto t0 = std::chrono::steady_clock::now();
    Execute(c);
    ++answered;
    const int64_t ns = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0).count();
    Put<uint64_t>(base_ + EnvChannelHeader::kBusyNs, Get<uint64_t>(base_ + EnvChannelHeader::kBusyNs) + ns);
    Put<uint64_t>(base_ + EnvChannelHeader::kAnswered, static_cast<uint64_t>(answered));
    response->store(now, std::memory_order_seq_cst);
    FutexWake(response);
    if (c == Command::kClose) return answered;
  }
}

}  // namespace critiq
