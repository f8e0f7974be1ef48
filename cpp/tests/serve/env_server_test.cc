// The environment server: its file's header, commands that give what the environments give in
// process (bit for bit), refusals that change nothing, snapshots, and the futex round trip.
#include "serve/env_server.h"

#include <gtest/gtest.h>
#include <linux/futex.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <thread>

#include "eval/evaluation.h"
#include "tasks.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

std::string FreshFile(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / (name + "-" + std::to_string(::getpid()));
  fs::remove(p);
  return p.string();
}

// The client's side of the file, as python/analysis/envs.py reads it.
struct Client {
  explicit Client(EnvServer& s) : base(s.base()), d(s.dims()) {
    for (int a = 0; a < kNumArrays; ++a) std::memcpy(&offset[a], base + EnvChannelHeader::kOffsets + 8 * a, 8);
  }
  template <typename T>
  T* At(int a) const {
    return reinterpret_cast<T*>(base + offset[a]);
  }
  void MaskOnly(int i) {
    for (uint32_t k = 0; k < d.num_envs; ++k) At<uint8_t>(kMask)[k] = (static_cast<int>(k) == i);
  }
  void MaskAll() { std::memset(At<uint8_t>(kMask), 1, d.num_envs); }
  uint32_t status() const { return *reinterpret_cast<uint32_t*>(base + EnvChannelHeader::kStatus); }
  std::string error() const { return reinterpret_cast<const char*>(base + EnvChannelHeader::kError); }
  unsigned char* base;
  EnvChannelDims d;
  uint64_t offset[kNumArrays] = {};
};

EnvServerOptions Options(const std::string& task, int num_envs, const std::string& file) {
  EnvServerOptions o;
  o.task = task;
  o.num_envs = num_envs;
  o.threads = 2;
  o.file = file;
  o.horizon = 0;
  return o;
}

TEST(EnvServerTest, HeaderDescribesTheTaskAndItsArrays) {
  const std::string file = FreshFile("env-server-header");
  EnvServer s(Options("drawer", 3, file));
  ASSERT_TRUE(fs::exists(file));
  const unsigned char* b = s.base();
  EXPECT_EQ(std::memcmp(b, kEnvChannelMagic, 8), 0);
  uint32_t v[16];
  std::memcpy(v, b + 8, sizeof v);
  auto env = MakeEnv("drawer", EnvOptions{});
  EXPECT_EQ(v[0], kEnvChannelVersion);
  EXPECT_EQ(v[2], 3u);
  EXPECT_EQ(v[3], static_cast<uint32_t>(env->action_dim()));
  EXPECT_EQ(v[4], static_cast<uint32_t>(env->student_obs_dim()));
  EXPECT_EQ(v[5], static_cast<uint32_t>(env->teacher_obs_dim()));
  EXPECT_EQ(v[6], 3u);
  EXPECT_EQ(v[7], static_cast<uint32_t>(env->horizon()));
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(b + EnvChannelHeader::kTask)), "drawer");
  const EnvChannelLayout l = LayoutOf(s.dims());
  EXPECT_EQ(fs::file_size(file), l.file_bytes);
  for (int a = 0; a < kNumArrays; ++a) EXPECT_EQ(l.offset[a] % 64, 0u);
  // A second server on the same file is refused; the first one's file stays.
  EXPECT_THROW(EnvServer(Options("drawer", 1, file)), std::runtime_error);
  EXPECT_TRUE(fs::exists(file));
}

TEST(EnvServerTest, RemovesItsFileAndRefusesBadTasks) {
  const std::string file = FreshFile("env-server-gone");
  { EnvServer s(Options("push", 1, file)); }
  EXPECT_FALSE(fs::exists(file));
  EnvServerOptions bad = Options("drawer", 1, file);
  bad.options = 99;
  EXPECT_THROW(EnvServer{bad}, std::runtime_error);
  EXPECT_FALSE(fs::exists(file));
}

// Every environment of the server, driven by the teacher through kExpert, walks the same
// episode as an Env in process given the same seeds and actions, bit for bit.
TEST(EnvServerTest, StepsEqualTheInProcessEnvironmentsBitForBit) {
  for (const std::string task : {"drawer", "nav"}) {
    const std::string file = FreshFile("env-server-steps");
    EnvServer s(Options(task, 3, file));
    Client c(s);
    auto env = MakeEnv(task, EnvOptions{});
    auto teacher = MakeTeacher(task, env->num_options());
    c.MaskAll();
    for (int i = 0; i < 3; ++i) {
      c.At<uint64_t>(kSeed)[i] = 77;
      c.At<int32_t>(kEpisode)[i] = i;
      c.At<uint8_t>(kSeedMode)[i] = 1;
      c.At<int32_t>(kContext)[i] = -1;
    }
    s.Execute(Command::kReset);
    ASSERT_EQ(c.status(), 0u) << c.error();
    for (int i = 0; i < 3; ++i) {
      env->Reset(EpisodeSeed(77, i));
      EXPECT_EQ(c.At<int32_t>(kContext)[i], env->context());
      TeacherObs tobs;
      StudentObs sobs;
      std::vector<float> a(env->action_dim());
      for (int t = 0; t < 60 && !env->done(); ++t) {
        env->TeacherObservation(&tobs);
        env->StudentObservation(&sobs);
        ASSERT_EQ(std::memcmp(c.At<float>(kTeacher) + i * c.d.teacher_dim, tobs.x.data(), 4 * tobs.x.size()), 0);
        ASSERT_EQ(std::memcmp(c.At<float>(kStudent) + i * c.d.student_dim, sobs.x.data(), 4 * sobs.x.size()), 0);
        teacher->Act(tobs, a.data());
        c.MaskOnly(i);
        s.Execute(Command::kExpert);
        ASSERT_EQ(std::memcmp(c.At<float>(kAction) + i * c.d.action_dim, a.data(), 4 * a.size()), 0);
        const StepResult r = env->Step(a.data());
        s.Execute(Command::kStep);
        ASSERT_EQ(c.status(), 0u) << c.error();
        EXPECT_EQ(c.At<double>(kReward)[i], r.reward);
        EXPECT_EQ(c.At<uint8_t>(kFlags)[i * kFlagCount + 5], r.done());
        EXPECT_EQ(c.At<int32_t>(kSteps)[i], env->steps());
      }
    }
  }
}

TEST(EnvServerTest, RefusedCommandsChangeNoEnvironment) {
  const std::string file = FreshFile("env-server-refused");
  EnvServer s(Options("drawer", 2, file));
  Client c(s);
  c.MaskAll();
  std::vector<float> before(c.At<float>(kStudent), c.At<float>(kStudent) + 2 * c.d.student_dim);
  for (uint32_t j = 0; j < 2 * c.d.action_dim; ++j) c.At<float>(kAction)[j] = 0.5f;
  c.At<float>(kAction)[c.d.action_dim + 1] = std::nanf("");
  s.Execute(Command::kStep);
  EXPECT_EQ(c.status(), kStatusBadValue);
  EXPECT_EQ(c.error(), "env 1: action[1] is nan (actions must be finite)");
  EXPECT_EQ(c.At<int32_t>(kSteps)[0], 0);  // env 0 did not step either
  EXPECT_EQ(std::memcmp(before.data(), c.At<float>(kStudent), 4 * before.size()), 0);
  c.At<float>(kAction)[c.d.action_dim + 1] = INFINITY;
  s.Execute(Command::kStep);
  EXPECT_EQ(c.error(), "env 1: action[1] is infinite (actions must be finite)");
  c.At<float>(kAction)[c.d.action_dim + 1] = 0.5f;
  s.Execute(Command::kStep);  // the server is unharmed
  EXPECT_EQ(c.status(), 0u) << c.error();
  EXPECT_EQ(c.At<int32_t>(kSteps)[1], 1);
  c.At<int32_t>(kContext)[0] = 3;
  s.Execute(Command::kReset);
  EXPECT_EQ(c.error(), "env 0: context 3 is not in -1..2");
  c.At<int32_t>(kContext)[0] = -1;
  s.Execute(static_cast<Command>(42));
  EXPECT_EQ(c.error(), "unknown command 42");
  c.At<uint8_t>(kMask)[1] = 2;  // reset-in-step is for step alone
  s.Execute(Command::kSave);
  EXPECT_EQ(c.error(), "env 1: mask 2 (0 or 1; 2 only with step)");
  // With step: env 0 steps, env 1 starts a new episode (its context given).
  c.At<int32_t>(kContext)[1] = 1;
  c.At<uint8_t>(kSeedMode)[1] = 0;
  s.Execute(Command::kStep);
  ASSERT_EQ(c.status(), kStatusOk) << c.error();
  EXPECT_EQ(c.At<int32_t>(kSteps)[0], 2);
  EXPECT_EQ(c.At<int32_t>(kSteps)[1], 0);
  EXPECT_EQ(c.At<int32_t>(kContext)[1], 1);
  // Stepping an ended episode is refused, not a bad value.
  EnvServer one(Options("coin", 1, FreshFile("env-server-ended")));
  Client d(one);
  d.MaskAll();
  for (int t = 0; t < 10000 && d.status() == kStatusOk; ++t) one.Execute(Command::kStep);
  EXPECT_EQ(d.status(), kStatusRefused);
  EXPECT_EQ(d.error(), "env 0: step after the episode ended (reset it first)");
}

TEST(EnvServerTest, SnapshotsRestoreTheEpisodeBitForBit) {
  const std::string file = FreshFile("env-server-snap");
  EnvServer s(Options("push", 1, file));
  Client c(s);
  c.MaskAll();
  c.At<uint64_t>(kSeed)[0] = 5;
  c.At<uint8_t>(kSeedMode)[0] = 0;
  c.At<int32_t>(kContext)[0] = 2;
  s.Execute(Command::kReset);
  ASSERT_EQ(c.At<int32_t>(kContext)[0], 2);
  auto drive = [&](int steps) {
    std::vector<float> trail;
    for (int t = 0; t < steps; ++t) {
      s.Execute(Command::kExpert);
      s.Execute(Command::kStep);
      trail.insert(trail.end(), c.At<float>(kTeacher), c.At<float>(kTeacher) + c.d.teacher_dim);
    }
    return trail;
  };
  drive(20);
  s.Execute(Command::kSave);
  std::vector<uint8_t> snap(c.At<uint8_t>(kSnapshot), c.At<uint8_t>(kSnapshot) + c.d.snapshot_bytes);
  const std::vector<float> first = drive(30);
  std::memcpy(c.At<uint8_t>(kSnapshot), snap.data(), snap.size());
  s.Execute(Command::kRestore);
  ASSERT_EQ(c.status(), 0u) << c.error();
  EXPECT_EQ(c.At<int32_t>(kSteps)[0], 20);
  EXPECT_EQ(drive(30), first);
  // Garbage and another task's snapshot are refused by name.
  std::memset(c.At<uint8_t>(kSnapshot), 0xAB, c.d.snapshot_bytes);
  s.Execute(Command::kRestore);
  EXPECT_EQ(c.error(), "env 0: not a snapshot of this server (bad tag)");
  std::memcpy(c.At<uint8_t>(kSnapshot), snap.data(), snap.size());
  c.At<uint8_t>(kSnapshot)[4] ^= 1;  // the simulator value count
  s.Execute(Command::kRestore);
  EXPECT_NE(c.error().find("another task or option count"), std::string::npos) << c.error();
}

// The round trip as a client in another thread makes it: request, futex, response; close ends
// Serve.
TEST(EnvServerTest, ServeAnswersEachRequestThenCloses) {
  const std::string file = FreshFile("env-server-serve");
  EnvServerOptions o = Options("drawer", 2, file);
  o.spin_us = 0;  // every request goes through the futex
  EnvServer s(o);
  Client c(s);
  auto* request = reinterpret_cast<std::atomic<uint32_t>*>(c.base + EnvChannelHeader::kRequest);
  auto* response = reinterpret_cast<std::atomic<uint32_t>*>(c.base + EnvChannelHeader::kResponse);
  int64_t answered = 0;
  std::thread server([&] { answered = s.Serve(); });
  auto call = [&](Command cmd) {
    std::memcpy(c.base + EnvChannelHeader::kCommand, &cmd, 4);
    const uint32_t r = request->fetch_add(1) + 1;
    ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(request), FUTEX_WAKE, 1, nullptr, nullptr, 0);
    for (uint32_t seen; (seen = response->load()) != r;) {
      ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(response), FUTEX_WAIT, seen, nullptr, nullptr, 0);
    }
    return c.status();
  };
  c.MaskAll();
  for (int t = 0; t < 10; ++t) {
    EXPECT_EQ(call(Command::kExpert), 0u);
    EXPECT_EQ(call(Command::kStep), 0u) << c.error();
  }
  EXPECT_EQ(c.At<int32_t>(kSteps)[0], 10);
  EXPECT_EQ(c.At<int32_t>(kSteps)[1], 10);
  call(Command::kClose);
  server.join();
  EXPECT_EQ(answered, 21);
}

}  // namespace
}  // namespace critiq
