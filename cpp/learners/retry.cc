// ReTRy and SAC: the round loop, its worker threads, the reset banks and the checkpoints.
#include "retry.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "run_io.h"
#include "state_bank.h"
#include "tasks.h"

namespace critiq {

nlohmann::json ToJson(const RetryConfig& c) {
  return {{"task", c.task},
          {"method", c.method},
          {"seed", c.seed},
          {"options", c.options},
          {"horizon", c.horizon},
          {"models_dir", c.models_dir},
          {"steps", c.steps},
          {"rounds", c.rounds},
          {"lanes", c.lanes},
          {"chunk", c.chunk},
          {"warmup", c.warmup},
          {"updates_per_step", c.updates_per_step},
          {"batch", c.batch},
          {"n_step", c.n_step},
          {"buffer", c.buffer},
          {"normalize", c.normalize},
          {"norm_min_std", c.norm_min_std},
          {"sac", ToJson(c.sac)},
          {"teacher_episodes", c.teacher_episodes},
          {"teacher_rollouts", c.teacher_rollouts},
          {"bank_size", c.bank_size},
          {"bank_replace", c.bank_replace},
          {"bank_sampling", c.bank_sampling},
          {"student_from_initial", c.student_from_initial},
          {"student_states", c.student_states},
          {"state_stride", c.state_stride},
          {"reset_share", c.reset_share},
          {"zero_velocities", c.zero_velocities},
          {"val_episodes", c.val_episodes},
          {"eval_episodes", c.eval_episodes},
          {"eval_seed", c.eval_seed},
          {"threads", c.threads}};
}

RetryConfig RetryConfigFromJson(const nlohmann::json& j) {
  RetryConfig c;
  const nlohmann::json& s = j.at("sac");
  j.at("task").get_to(c.task);
  j.at("method").get_to(c.method);
  j.at("seed").get_to(c.seed);
  j.at("options").get_to(c.options);
  j.at("horizon").get_to(c.horizon);
  j.at("models_dir").get_to(c.models_dir);
  j.at("steps").get_to(c.steps);
  j.at("rounds").get_to(c.rounds);
  j.at("lanes").get_to(c.lanes);
  j.at("chunk").get_to(c.chunk);
  j.at("warmup").get_to(c.warmup);
  j.at("updates_per_step").get_to(c.updates_per_step);
  j.at("batch").get_to(c.batch);
  c.n_step = j.value("n_step", 1);
  j.at("buffer").get_to(c.buffer);
  j.at("normalize").get_to(c.normalize);
  j.at("norm_min_std").get_to(c.norm_min_std);
  s.at("hidden").get_to(c.sac.hidden);
  s.at("actor_lr").get_to(c.sac.actor_lr);
  s.at("critic_lr").get_to(c.sac.critic_lr);
  s.at("alpha_lr").get_to(c.sac.alpha_lr);
  s.at("gamma").get_to(c.sac.gamma);
  s.at("tau").get_to(c.sac.tau);
  s.at("init_alpha").get_to(c.sac.init_alpha);
  s.at("target_entropy_per_dim").get_to(c.sac.target_entropy_per_dim);
  s.at("log_std_min").get_to(c.sac.log_std_min);
  s.at("log_std_max").get_to(c.sac.log_std_max);
  if (s.contains("q_max") && !s.at("q_max").is_null()) s.at("q_max").get_to(c.sac.q_max);
  j.at("teacher_episodes").get_to(c.teacher_episodes);
  j.at("teacher_rollouts").get_to(c.teacher_rollouts);
  j.at("bank_size").get_to(c.bank_size);
  c.bank_replace = j.value("bank_replace", std::string("reservoir"));  // older runs: reservoir
  c.bank_sampling = j.value("bank_sampling", std::string("uniform"));
  c.student_from_initial = j.value("student_from_initial", false);
  j.at("student_states").get_to(c.student_states);
  j.at("state_stride").get_to(c.state_stride);
  j.at("reset_share").get_to(c.reset_share);
  j.at("zero_velocities").get_to(c.zero_velocities);
  j.at("val_episodes").get_to(c.val_episodes);
  j.at("eval_episodes").get_to(c.eval_episodes);
  j.at("eval_seed").get_to(c.eval_seed);
  j.at("threads").get_to(c.threads);
  return c;
}

void Validate(const RetryConfig& c) {
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  if (c.method != "sac" && c.method != "retry") {
    fail("unknown method '" + c.method + "' (expected sac, retry)");
  }
  if (c.method == "retry" && c.task == "pendulum") {
    fail("method retry needs successful teacher episodes, and pendulum has no success condition");
  }
  if (c.steps < 1) fail("steps must be >= 1, got " + std::to_string(c.steps));
  if (c.rounds < 1 || c.rounds > c.steps) fail("rounds must be in 1..steps, got " + std::to_string(c.rounds));
  if (c.lanes < 1 || c.lanes > 256) fail("lanes must be in 1..256, got " + std::to_string(c.lanes));
  if (c.chunk < 1) fail("chunk must be >= 1, got " + std::to_string(c.chunk));
  if (c.warmup < 0) fail("warmup must be >= 0, got " + std::to_string(c.warmup));
  if (!(c.updates_per_step >= 0.0 && c.updates_per_step <= 1000.0)) {
    fail("updates_per_step must be in [0, 1000], got " + std::to_string(c.updates_per_step));
  }
  if (c.batch < 1 || c.batch > (1 << 20)) fail("batch must be in 1..1048576, got " + std::to_string(c.batch));
  if (c.n_step < 1 || c.n_step > 100) fail("n_step must be in 1..100, got " + std::to_string(c.n_step));
  if (c.buffer < 1) fail("buffer must be >= 1, got " + std::to_string(c.buffer));
  if (!(c.norm_min_std > 0.f && std::isfinite(c.norm_min_std))) fail("norm_min_std must be finite and > 0");
  if (c.horizon < 0) fail("horizon must be >= 0, got " + std::to_string(c.horizon));
  if (c.teacher_episodes < 0 || c.teacher_rollouts < 0) fail("teacher_episodes and teacher_rollouts must be >= 0");
  if (c.bank_size < 1 || c.student_states < 1) fail("bank_size and student_states must be >= 1");
  if (c.bank_replace != "uniform" && c.bank_replace != "reservoir") {
    fail("unknown bank_replace '" + c.bank_replace + "' (expected uniform, reservoir)");
  }
  if (c.bank_sampling != "uniform" && c.bank_sampling != "by_level") {
    fail("unknown bank_sampling '" + c.bank_sampling + "' (expected uniform, by_level)");
  }
  if (c.state_stride < 1) fail("state_stride must be >= 1, got " + std::to_string(c.state_stride));
  if (!(c.reset_share >= 0.0 && c.reset_share <= 1.0)) {
    fail("reset_share must be in [0, 1], got " + std::to_string(c.reset_share));
  }
  if (c.val_episodes < 1 || c.eval_episodes < 1) fail("evaluation episodes must be >= 1");
  if (c.threads < 1 || c.threads > 256) fail("threads must be in 1..256, got " + std::to_string(c.threads));
  Validate(c.sac);
}

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// ---- Worker threads: items of a job go to whichever thread is free; every item owns the state
// it touches (a lane, a rollout slot), so results never depend on the assignment. ----
class WorkerPool {
 public:
  explicit WorkerPool(int threads) {
    for (int slot = 1; slot < threads; ++slot) workers_.emplace_back([this, slot] { Loop(slot); });
  }
  ~WorkerPool() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
  }
  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Starts fn(item, slot) for items [0, n) on the background threads (slots 1..) and returns;
  // fn must live until Wait(). With no background threads nothing is allocated: Wait() runs it.
  template <typename F>
  void Launch(int n, F& fn) {
    if (workers_.empty()) {
      inline_n_ = n;
      inline_fn_ = &fn;
      inline_call_ = [](void* f, int i, int slot) { (*static_cast<F*>(f))(i, slot); };
      return;
    }
    auto job = std::make_shared<Job>();
    job->fn = [&fn](int i, int slot) { fn(i, slot); };
    job->n = n;
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = job;
      ++generation_;
    }
    wake_.notify_all();
  }
  // The calling thread (slot 0) takes what is left, then waits for every item; rethrows the
  // first exception an item threw.
  void Wait() {
    if (workers_.empty()) {
      const int n = inline_n_;
      inline_n_ = 0;
      for (int i = 0; i < n; ++i) inline_call_(inline_fn_, i, 0);
      return;
    }
    std::shared_ptr<Job> job;
    {
      std::lock_guard<std::mutex> lock(mu_);
      job = job_;
    }
    if (!job) return;
    Work(*job, 0);
    std::unique_lock<std::mutex> lock(job->mu);
    job->done.wait(lock, [&] { return job->finished == job->n; });
    if (job->error) std::rethrow_exception(job->error);
  }
  template <typename F>
  void Run(int n, F fn) {
    Launch(n, fn);
    Wait();
  }

 private:
  struct Job {
    std::function<void(int, int)> fn;
    int n = 0;
    std::atomic<int> next{0};
    int finished = 0;  // guarded by mu
    std::exception_ptr error;
    std::mutex mu;
    std::condition_variable done;
  };

  static void Work(Job& job, int slot) {
    for (;;) {
      const int i = job.next.fetch_add(1);
      if (i >= job.n) return;
      std::exception_ptr error;
      try {
        job.fn(i, slot);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(job.mu);
      if (error && !job.error) job.error = error;
      if (++job.finished == job.n) job.done.notify_all();
    }
  }
  void Loop(int slot) {
    uint64_t seen = 0;
    for (;;) {
      std::shared_ptr<Job> job;
      {
        std::unique_lock<std::mutex> lock(mu_);
        wake_.wait(lock, [&] { return quit_ || generation_ != seen; });
        if (quit_) return;
        seen = generation_;
        job = job_;
      }
      Work(*job, slot);
    }
  }

  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable wake_;
  std::shared_ptr<Job> job_;
  uint64_t generation_ = 0;
  bool quit_ = false;
  // The job when there are no background threads.
  int inline_n_ = 0;
  void* inline_fn_ = nullptr;
  void (*inline_call_)(void*, int, int) = nullptr;
};

// ---- Student lanes: each steps its own environment with its own random stream. ----
struct EpisodeEnd {
  double ret = 0.0;
  int length = 0;
  bool success = false;
  bool from_bank = false;
  int start_tried = 0;  // options already tried at the start (bank states can have some)
};

struct Lane {
  std::unique_ptr<Env> env;
  Rng rng;
  bool in_episode = false;
  bool from_bank = false;
  int start_tried = 0;
  double ep_return = 0.0;
  int ep_length = 0;
  // This chunk's output: n transitions (column-major; n-step ones when n_step > 1), the states
  // offered to D_student, the episodes that ended.
  int n = 0;
  std::vector<float> obs, act, reward, next_obs;
  std::vector<uint8_t> terminal, steps;
  NStepRing ring;  // n-step returns: the steps whose transition is not complete yet
  std::vector<EnvSnapshot> visited;
  int n_visited = 0;
  std::vector<EpisodeEnd> ended;
  // Scratch.
  StudentObs sobs, snext;
  InferWorkspace ws;
  std::vector<float> x, head;
};

// What the lanes read (nothing writes it while they run).
struct CollectContext {
  const RetryConfig* c = nullptr;
  const Mlp* actor = nullptr;       // the policy as of the chunk's start
  const Normalizer* norm = nullptr;
  const StateBank* bank = nullptr;  // D_teacher
  bool random = false;              // warm-up: uniform actions
  bool keep_states = false;         // offer visited states to D_student
};

void StartEpisode(Lane& l, const CollectContext& cx) {
  const bool from_bank = cx.c->method == "retry" && !cx.bank->items.empty() &&
                         l.rng.Uniform() >= cx.c->reset_share;
  if (from_bank) {
    l.env->Restore(cx.bank->Sample(l.rng, cx.c->bank_sampling == "by_level"));
    if (cx.c->zero_velocities) l.env->ZeroVelocities();
  } else {
    l.env->Reset(l.rng.Next());
  }
  l.from_bank = from_bank;
  l.start_tried = l.env->num_tried();
  l.in_episode = true;
  l.ep_return = 0.0;
  l.ep_length = 0;
}

void Collect(Lane& l, int steps, const CollectContext& cx) {
  Env& env = *l.env;
  const int d = env.student_obs_dim(), na = env.action_dim();
  const int cap = steps + l.ring.n();  // every step, plus open entries flushed at an episode end
  l.n = 0;
  l.n_visited = 0;
  l.ended.clear();
  l.obs.resize(static_cast<size_t>(cap) * d);
  l.next_obs.resize(static_cast<size_t>(cap) * d);
  l.act.resize(static_cast<size_t>(cap) * na);
  l.reward.resize(cap);
  l.terminal.resize(cap);
  l.steps.resize(cap);
  auto emit = [&](const float* o, const float* a, float r, const float* o2, bool terminal, int k) {
    const size_t t = static_cast<size_t>(l.n++);
    std::memcpy(&l.obs[t * d], o, sizeof(float) * d);
    std::memcpy(&l.act[t * na], a, sizeof(float) * na);
    std::memcpy(&l.next_obs[t * d], o2, sizeof(float) * d);
    l.reward[t] = r;
    l.terminal[t] = terminal ? 1 : 0;
    l.steps[t] = static_cast<uint8_t>(k);
  };
  for (int t = 0; t < steps; ++t) {
    if (!l.in_episode) StartEpisode(l, cx);
    env.StudentObservation(&l.sobs);
    if (cx.keep_states && l.ep_length % cx.c->state_stride == 0 &&
        !(l.from_bank && cx.c->student_from_initial)) {
      if (l.n_visited == static_cast<int>(l.visited.size())) l.visited.emplace_back();
      env.Save(&l.visited[l.n_visited++]);
    }
    float* a = l.ring.Open(l.sobs.x.data());
    if (cx.random) {
      for (int i = 0; i < na; ++i) a[i] = static_cast<float>(l.rng.Uniform(-1.0, 1.0));
    } else {
      cx.norm->Apply(l.sobs.x.data(), l.x.data());
      ActTanhGaussian(*cx.actor, l.x.data(), false, cx.c->sac.log_std_min, cx.c->sac.log_std_max,
                      l.rng, &l.ws, l.head.data(), a);
    }
    const StepResult sr = env.Step(a);
    env.StudentObservation(&l.snext);
    l.ring.Close(static_cast<float>(sr.reward), l.snext.x.data(), sr.terminal(), sr.done(), emit);
    l.ep_return += sr.reward;
    ++l.ep_length;
    if (sr.done()) {
      l.ended.push_back({l.ep_return, l.ep_length, sr.success, l.from_bank, l.start_tried});
      l.in_episode = false;
    }
  }
}

// ---- The teacher from the environment's current state to the episode's end. ----
struct TeacherRollout {
  bool success = false;
  int steps = 0;
  std::vector<EnvSnapshot> states;  // every state_stride-th state before a step
  int n_states = 0;
};

void RunTeacher(Env& env, const Teacher& teacher, int stride, TeacherRollout* out) {
  TeacherObs tobs;
  std::vector<float> a(env.action_dim());
  StepResult sr;
  out->n_states = 0;
  out->steps = 0;
  while (!env.done()) {
    if (out->steps % stride == 0) {
      if (out->n_states == static_cast<int>(out->states.size())) out->states.emplace_back();
      env.Save(&out->states[out->n_states++]);
    }
    env.TeacherObservation(&tobs);
    teacher.Act(tobs, a.data());
    sr = env.Step(a.data());
    ++out->steps;
  }
  out->success = sr.success;
}

// A copy of the weights without the training caches.
Mlp WeightsOnly(const Mlp& src) {
  Mlp m(src.sizes(), src.hidden_activation(), src.output_activation());
  m.CopyFrom(src);
  return m;
}

bool AllFinite(const float* p, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(p[i])) return false;
  }
  return true;
}

// ---- Checkpoint serialisation. ----
constexpr char kCkptMagic[8] = {'C', 'R', 'Q', 'C', 'K', 'P', 'T', '\1'};
constexpr char kCkptEnd[8] = {'C', 'R', 'Q', 'E', 'N', 'D', '\0', '\1'};
constexpr uint32_t kCkptVersion = 2;  // 2: n-step rings, bank_replace
constexpr size_t kCkptHeader = 8 + 4 + 8 + 8;  // magic, version, payload bytes, FNV-1a of payload

uint64_t Fnv1a(const char* p, size_t n) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(p[i]);
    h *= 0x100000001b3ull;
  }
  return h;
}

template <typename T>
void Put(std::ostream& out, const T& v) {
  static_assert(std::is_trivially_copyable<T>::value, "POD only");
  out.write(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <typename T>
void PutVec(std::ostream& out, const std::vector<T>& v) {
  Put(out, static_cast<uint64_t>(v.size()));
  out.write(reinterpret_cast<const char*>(v.data()), sizeof(T) * v.size());
}
void PutString(std::ostream& out, const std::string& s) {
  Put(out, static_cast<uint64_t>(s.size()));
  out.write(s.data(), s.size());
}

// Reads from a checkpoint payload already checked for length and checksum; a short read here
// means a format bug or a foreign file, still reported by name.
class Reader {
 public:
  Reader(std::istream& in, std::string source) : in_(in), source_(std::move(source)) {}
  [[noreturn]] void Fail(const std::string& what) const {
    throw std::runtime_error("checkpoint '" + source_ + "' is corrupt: " + what);
  }
  template <typename T>
  T Get() {
    T v;
    in_.read(reinterpret_cast<char*>(&v), sizeof(T));
    if (in_.gcount() != static_cast<std::streamsize>(sizeof(T))) Fail("unexpected end");
    return v;
  }
  template <typename T>
  void GetVec(std::vector<T>* v, uint64_t max_size) {
    const auto n = Get<uint64_t>();
    if (n > max_size) Fail("a length of " + std::to_string(n));
    v->resize(n);
    in_.read(reinterpret_cast<char*>(v->data()), sizeof(T) * n);
    if (in_.gcount() != static_cast<std::streamsize>(sizeof(T) * n)) Fail("unexpected end");
  }
  std::string GetString(uint64_t max_size) {
    std::vector<char> v;
    GetVec(&v, max_size);
    return std::string(v.begin(), v.end());
  }
  std::istream& stream() { return in_; }
  const std::string& source() const { return source_; }

 private:
  std::istream& in_;
  std::string source_;
};

void PutSnapshot(std::ostream& out, const EnvSnapshot& s) {
  PutVec(out, s.sim);
  PutVec(out, s.tried);
  Put(out, static_cast<int32_t>(s.context));
  Put(out, static_cast<int32_t>(s.steps));
  Put(out, static_cast<uint8_t>(s.done));
}
void GetSnapshot(Reader& r, EnvSnapshot* s) {
  r.GetVec(&s->sim, 1 << 20);
  r.GetVec(&s->tried, 1 << 10);
  s->context = r.Get<int32_t>();
  s->steps = r.Get<int32_t>();
  s->done = r.Get<uint8_t>() != 0;
}
void PutBank(std::ostream& out, const StateBank& b) {
  Put(out, b.offered);
  Put(out, static_cast<uint64_t>(b.items.size()));
  for (const auto& s : b.items) PutSnapshot(out, s);
}
void GetBank(Reader& r, StateBank* b) {
  b->offered = r.Get<int64_t>();
  const auto n = r.Get<uint64_t>();
  if (n > static_cast<uint64_t>(b->capacity)) r.Fail("a bank of " + std::to_string(n) + " states");
  b->items.resize(n);
  for (auto& s : b->items) GetSnapshot(r, &s);
  b->Recount();
}

// Writes header + payload to a temporary file, flushes it to disk, then renames it over `path`:
// a kill at any moment leaves either the previous checkpoint or the new one, never a mix.
void WriteCheckpointFile(const std::string& path, const std::string& payload) {
  std::string header(kCkptHeader, '\0');
  const uint64_t size = payload.size(), hash = Fnv1a(payload.data(), payload.size());
  std::memcpy(&header[0], kCkptMagic, 8);
  std::memcpy(&header[8], &kCkptVersion, 4);
  std::memcpy(&header[12], &size, 8);
  std::memcpy(&header[20], &hash, 8);
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) throw std::runtime_error("cannot write '" + tmp + "'");
  auto write_all = [&](const std::string& s) {
    size_t done = 0;
    while (done < s.size()) {
      const ssize_t k = ::write(fd, s.data() + done, s.size() - done);
      if (k <= 0) {
        ::close(fd);
        throw std::runtime_error("cannot write '" + tmp + "': " + std::strerror(errno));
      }
      done += static_cast<size_t>(k);
    }
  };
  write_all(header);
  write_all(payload);
  if (::fsync(fd) != 0 || ::close(fd) != 0) throw std::runtime_error("cannot flush '" + tmp + "'");
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot rename '" + tmp + "' to '" + path + "': " + ec.message());
}

// Reads and checks a whole checkpoint file; returns its payload.
std::string ReadCheckpointFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("no checkpoint to resume: cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kCkptMagic, 8) != 0) {
    if (bytes.size() < 8 && std::memcmp(bytes.data(), kCkptMagic, bytes.size()) == 0) {
      throw std::runtime_error("checkpoint '" + path + "' is truncated (" + std::to_string(bytes.size()) + " bytes)");
    }
    throw std::runtime_error("'" + path + "' is not a checkpoint (bad magic)");
  }
  if (bytes.size() < kCkptHeader) {
    throw std::runtime_error("checkpoint '" + path + "' is truncated (" + std::to_string(bytes.size()) + " bytes)");
  }
  uint32_t version;
  uint64_t size, hash;
  std::memcpy(&version, &bytes[8], 4);
  std::memcpy(&size, &bytes[12], 8);
  std::memcpy(&hash, &bytes[20], 8);
  if (version != kCkptVersion) {
    throw std::runtime_error("checkpoint '" + path + "' has format version " + std::to_string(version) +
                             "; this build reads version " + std::to_string(kCkptVersion));
  }
  if (bytes.size() - kCkptHeader != size) {
    throw std::runtime_error("checkpoint '" + path + "' is truncated (" +
                             std::to_string(bytes.size() - kCkptHeader) + " of " +
                             std::to_string(size) + " payload bytes)");
  }
  if (Fnv1a(bytes.data() + kCkptHeader, size) != hash) {
    throw std::runtime_error("checkpoint '" + path + "' is corrupt (checksum mismatch)");
  }
  return bytes.substr(kCkptHeader);
}

// Everything a round boundary needs to continue bit for bit.
struct RunState {
  int rounds_done = 0;
  int64_t env_steps = 0, teacher_env_steps = 0, nonfinite_transitions = 0;
  double elapsed_s = 0.0;     // wall time of earlier processes of this run
  double train_time_s = 0.0;  // student phases so far
  bool norm_fitted = false;
  Normalizer norm;
  std::unique_ptr<SacAgent> agent;
  ReplayBuffer buffer;
  Rng update_rng, bank_rng;
  std::vector<Lane> lanes;
  StateBank bank, student;  // D_teacher, D_student
  double best_success = -1.0, best_return = -std::numeric_limits<double>::infinity();
  int best_round = 0;
  std::vector<float> best_params;
  std::vector<RetryRow> rows;
};

// Counts the teacher's steps and offers every state of its successful rollouts to D_teacher, in
// rollout order; returns how many succeeded.
int AddSuccessfulRollouts(const std::vector<TeacherRollout>& ro, RunState* s) {
  int ok = 0;
  for (const TeacherRollout& r : ro) {
    s->teacher_env_steps += r.steps;
    if (!r.success) continue;
    ++ok;
    for (int k = 0; k < r.n_states; ++k) s->bank.Offer(r.states[k], s->bank_rng);
  }
  return ok;
}

void PutRng(std::ostream& out, const Rng& r) { Put(out, r.GetState()); }
void GetRng(Reader& r, Rng* rng) { rng->SetState(r.Get<Rng::State>()); }

std::string SaveState(const RetryConfig& c, const RunState& s, double elapsed_s) {
  std::ostringstream out(std::ios::binary);
  PutString(out, ToJson(c).dump());
  Put(out, static_cast<int32_t>(s.rounds_done));
  Put(out, s.env_steps);
  Put(out, s.teacher_env_steps);
  Put(out, s.nonfinite_transitions);
  Put(out, elapsed_s);
  Put(out, s.train_time_s);
  Put(out, static_cast<uint8_t>(s.norm_fitted));
  PutVec(out, std::vector<float>(s.norm.mean.data(), s.norm.mean.data() + s.norm.mean.size()));
  PutVec(out, std::vector<float>(s.norm.inv_std.data(), s.norm.inv_std.data() + s.norm.inv_std.size()));
  s.agent->SaveTo(out);
  s.buffer.SaveTo(out);
  PutRng(out, s.update_rng);
  PutRng(out, s.bank_rng);
  Put(out, static_cast<uint32_t>(s.lanes.size()));
  EnvSnapshot snap;
  for (const Lane& l : s.lanes) {
    PutRng(out, l.rng);
    Put(out, static_cast<uint8_t>(l.in_episode));
    Put(out, static_cast<uint8_t>(l.from_bank));
    Put(out, static_cast<int32_t>(l.start_tried));
    Put(out, l.ep_return);
    Put(out, static_cast<int32_t>(l.ep_length));
    l.ring.SaveTo(out);
    l.env->Save(&snap);
    PutSnapshot(out, snap);
  }
  PutBank(out, s.bank);
  PutBank(out, s.student);
  Put(out, s.best_success);
  Put(out, s.best_return);
  Put(out, static_cast<int32_t>(s.best_round));
  PutVec(out, s.best_params);
  PutVec(out, s.rows);
  out.write(kCkptEnd, 8);
  if (!out) throw std::runtime_error("cannot serialise the checkpoint");
  return out.str();
}

void LoadState(const std::string& payload, const std::string& source, RunState* s) {
  std::istringstream in(payload, std::ios::binary);
  Reader r(in, source);
  r.GetString(1 << 20);  // the config, read before the state was built
  s->rounds_done = r.Get<int32_t>();
  s->env_steps = r.Get<int64_t>();
  s->teacher_env_steps = r.Get<int64_t>();
  s->nonfinite_transitions = r.Get<int64_t>();
  s->elapsed_s = r.Get<double>();
  s->train_time_s = r.Get<double>();
  s->norm_fitted = r.Get<uint8_t>() != 0;
  std::vector<float> mean, inv_std;
  r.GetVec(&mean, 1 << 20);
  r.GetVec(&inv_std, 1 << 20);
  if (mean.size() != static_cast<size_t>(s->norm.mean.size()) || inv_std.size() != mean.size()) {
    r.Fail("normaliser size");
  }
  s->norm.mean = Eigen::Map<Eigen::VectorXf>(mean.data(), mean.size());
  s->norm.inv_std = Eigen::Map<Eigen::VectorXf>(inv_std.data(), inv_std.size());
  s->agent->LoadFrom(in, source);
  s->buffer.LoadFrom(in, source);
  GetRng(r, &s->update_rng);
  GetRng(r, &s->bank_rng);
  if (r.Get<uint32_t>() != s->lanes.size()) r.Fail("lane count");
  EnvSnapshot snap;
  for (Lane& l : s->lanes) {
    GetRng(r, &l.rng);
    l.in_episode = r.Get<uint8_t>() != 0;
    l.from_bank = r.Get<uint8_t>() != 0;
    l.start_tried = r.Get<int32_t>();
    l.ep_return = r.Get<double>();
    l.ep_length = r.Get<int32_t>();
    l.ring.LoadFrom(in, source);
    GetSnapshot(r, &snap);
    l.env->Restore(snap);
  }
  GetBank(r, &s->bank);
  GetBank(r, &s->student);
  s->best_success = r.Get<double>();
  s->best_return = r.Get<double>();
  s->best_round = r.Get<int32_t>();
  r.GetVec(&s->best_params, 1ull << 32);
  r.GetVec(&s->rows, 1 << 20);
  char end[8];
  in.read(end, 8);
  if (in.gcount() != 8 || std::memcmp(end, kCkptEnd, 8) != 0) r.Fail("missing end marker");
  if (s->best_params.size() != static_cast<size_t>(s->agent->actor().NumParams())) r.Fail("best actor size");
}

// ---- metrics.csv ----
void WriteCsvHeader(std::ostream& csv) {
  csv << "round,wall_time_s,env_steps,teacher_env_steps,updates,loss/critic,loss/actor,loss/alpha,"
         "sac/alpha,sac/entropy,sac/q_mean,train/episodes,train/return,train/success,"
         "train/bank_starts,train/success_initial,train/success_recovery,bank/size,"
         "bank/recovery_share,bank/student_states,bank/teacher_rollouts,"
         "bank/teacher_success,eval/val_success,eval/val_return,eval/val_exploration_level,"
         "faults/skipped_updates,faults/nonfinite_transitions,time/train_s,time/update_s,"
         "time/teacher_s,time/eval_s\n";
}

void WriteCsvRow(std::ostream& csv, const RetryRow& r) {
  char buf[1024];
  std::snprintf(buf, sizeof(buf),
                "%d,%.3f,%lld,%lld,%lld,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%d,%.4f,%.4f,%.4f,%.4f,%.4f,"
                "%lld,%.4f,%lld,%d,%.4f,%.4f,%.4f,%d,%lld,%lld,%.3f,%.3f,%.3f,%.3f\n",
                r.round, r.wall_time_s, static_cast<long long>(r.env_steps),
                static_cast<long long>(r.teacher_env_steps), static_cast<long long>(r.updates),
                r.loss_critic, r.loss_actor, r.loss_alpha, r.alpha, r.entropy, r.q_mean,
                r.train_episodes, r.train_return, r.train_success, r.train_bank_starts,
                r.train_success_initial, r.train_success_recovery, static_cast<long long>(r.bank_size),
                r.bank_recovery_share, static_cast<long long>(r.student_states),
                r.teacher_rollouts, r.teacher_success, r.val_success, r.val_return,
                r.val_exploration_level, static_cast<long long>(r.skipped_updates),
                static_cast<long long>(r.nonfinite_transitions), r.time_train_s, r.time_update_s,
                r.time_teacher_s, r.time_eval_s);
  csv << buf;
}

// Updates owed once `steps` env steps have been collected.
int64_t UpdatesDue(const RetryConfig& c, int64_t steps) {
  if (steps <= c.warmup) return 0;
  return static_cast<int64_t>(std::floor(static_cast<double>(steps - c.warmup) * c.updates_per_step));
}

constexpr int kEvalGroups = 4;              // validation episodes run as this many seed streams
constexpr int64_t kMaxSkippedInARow = 1000; // then the run stops: something is badly wrong

// The config at the start of a checkpoint payload.
RetryConfig ConfigFromPayload(const std::string& payload, const std::string& source) {
  std::istringstream in(payload, std::ios::binary);
  Reader r(in, source);
  try {
    return RetryConfigFromJson(nlohmann::json::parse(r.GetString(1 << 20)));
  } catch (const nlohmann::json::exception& e) {
    r.Fail(std::string("config: ") + e.what());
  }
}

}  // namespace

RetryConfig ReadCheckpointConfig(const std::string& out_dir) {
  const std::string path = out_dir + "/checkpoint.bin";
  return ConfigFromPayload(ReadCheckpointFile(path), path);
}

RetryResult TrainRetry(const RetryConfig& config, const std::string& out_dir, const RunOptions& run) {
  const auto t_start = Clock::now();
  const std::string ckpt_path = out_dir + "/checkpoint.bin";
  std::string resume_payload;
  RetryConfig c = config;
  if (run.resume) {
    if (out_dir.empty()) throw std::invalid_argument("resume needs a run folder");
    resume_payload = ReadCheckpointFile(ckpt_path);
    c = ConfigFromPayload(resume_payload, ckpt_path);
    c.threads = config.threads;  // execution only: the results do not depend on it
    if (run.extend_rounds > 0) {
      // Rounds of equal size are all a run's budget changes: a run started with the new one
      // takes the same rounds up to the checkpoint (its last round, which skips the teacher
      // phase, is never checkpointed).
      if (c.steps % c.rounds != 0) {
        throw std::invalid_argument("cannot extend '" + out_dir + "': its " + std::to_string(c.steps) +
                                    " steps are not whole rounds of " + std::to_string(c.rounds));
      }
      c.steps = c.steps / c.rounds * run.extend_rounds;
      c.rounds = run.extend_rounds;
    }
    // A kill during a checkpoint leaves a temporary file; the renamed checkpoint is whole.
    for (const auto& e : std::filesystem::directory_iterator(out_dir)) {
      if (e.path().filename().string().rfind("checkpoint.bin.tmp.", 0) == 0) std::filesystem::remove(e.path());
    }
  }
  Validate(c);
  const bool retry = c.method == "retry";

  // 1. Environments (one per lane, one per worker thread), teacher, agent, buffer, banks.
  EnvOptions eo;
  eo.options = c.options;
  eo.horizon = c.horizon;
  eo.models_dir = c.models_dir;
  WorkerPool pool(c.threads);
  std::vector<std::unique_ptr<Env>> slot_env(c.threads);
  for (auto& e : slot_env) e = MakeEnv(c.task, eo);
  Env& env0 = *slot_env[0];
  const int obs_dim = env0.student_obs_dim(), act_dim = env0.action_dim();
  const std::unique_ptr<Teacher> teacher = retry ? MakeTeacher(c.task, env0.num_options()) : nullptr;

  RunState s;
  Rng init_rng = Rng::Stream(c.seed, 0x1417);
  s.agent = std::make_unique<SacAgent>(obs_dim, act_dim, c.sac, init_rng);
  s.buffer = ReplayBuffer(obs_dim, act_dim, c.buffer);
  s.norm = Normalizer::Identity(obs_dim);
  s.update_rng = Rng::Stream(c.seed, 0x0DA7E);
  s.bank_rng = Rng::Stream(c.seed, 0xBA4C);
  s.bank.capacity = c.bank_size;
  s.bank.reservoir = c.bank_replace == "reservoir";
  s.student.capacity = c.student_states;
  s.student.reservoir = false;
  s.lanes.resize(c.lanes);
  for (int i = 0; i < c.lanes; ++i) {
    Lane& l = s.lanes[i];
    l.env = MakeEnv(c.task, eo);
    l.rng = Rng::Stream(c.seed, 0x1A0E0000ull + i);
    l.ws = s.agent->actor().MakeWorkspace();
    l.ring = NStepRing(c.n_step, obs_dim, act_dim, c.sac.gamma);
    l.x.resize(obs_dim);
    l.head.resize(2 * act_dim);
  }
  const uint64_t val_seed = Rng::Stream(c.seed, 0x5EED).Next();
  s.best_params = s.agent->actor().GetParams();

  std::ofstream csv;
  auto open_csv = [&]() {
    csv.open(out_dir + "/metrics.csv", std::ios::trunc);
    if (!csv) throw std::runtime_error("cannot write '" + out_dir + "/metrics.csv'");
    WriteCsvHeader(csv);
  };
  auto log = [&](const char* fmt, auto... args) {
    if (!run.progress) return;
    std::fprintf(stderr, "[%s %s seed %llu] ", c.task.c_str(), c.method.c_str(),
                 static_cast<unsigned long long>(c.seed));
    std::fprintf(stderr, fmt, args...);
    std::fprintf(stderr, "\n");
  };

  if (run.resume) {
    LoadState(resume_payload, ckpt_path, &s);
    resume_payload.clear();
    if (run.extend_rounds > 0) {
      if (s.rounds_done >= c.rounds) {
        throw std::invalid_argument("cannot extend '" + out_dir + "' to " + std::to_string(c.rounds) +
                                    " rounds: its checkpoint has done " + std::to_string(s.rounds_done));
      }
      WriteJsonAtomic(out_dir + "/config.json", ToJson(c));
    }
    open_csv();
    for (const RetryRow& r : s.rows) WriteCsvRow(csv, r);
    csv.flush();
    log("resumed after round %d/%d (%lld env steps)", s.rounds_done, c.rounds,
        static_cast<long long>(s.env_steps));
  } else {
    if (!out_dir.empty()) {
      WriteJsonAtomic(out_dir + "/config.json", ToJson(c));
      open_csv();
    }
    // 2. ReTRy's initial bank: every state of the successful teacher episodes.
    if (retry && c.teacher_episodes > 0) {
      const auto t0 = Clock::now();
      std::vector<TeacherRollout> ro(c.teacher_episodes);
      pool.Run(c.teacher_episodes, [&](int i, int slot) {
        Env& e = *slot_env[slot];
        e.Reset(Rng::Stream(c.seed, 0x7EAC0000ull + i).Next());
        RunTeacher(e, *teacher, c.state_stride, &ro[i]);
      });
      const int ok = AddSuccessfulRollouts(ro, &s);
      log("initial bank: %lld states from %d/%d successful teacher episodes (%.1f s)",
          static_cast<long long>(s.bank.items.size()), ok, c.teacher_episodes, Since(t0));
    }
  }

  // 3. Rounds.
  Mlp rollout_actor = WeightsOnly(s.agent->actor());  // the lanes' copy, refreshed per chunk
  TransitionBatch tb;
  int checkpoints = 0;
  auto last_checkpoint = Clock::now();
  RetryResult res;
  res.config = c;
  int64_t skipped_in_a_row = 0;
  for (int round = s.rounds_done + 1; round <= c.rounds; ++round) {
    RetryRow row;
    row.round = round;
    const int64_t skipped_before = s.agent->skipped_updates();
    double sum_critic = 0.0, sum_actor = 0.0, sum_alpha_loss = 0.0, sum_entropy = 0.0, sum_q = 0.0;
    int64_t n_stats = 0;
    int64_t round_bank_starts = 0, round_successes = 0;
    int64_t initial_starts = 0, initial_successes = 0, recovery_starts = 0, recovery_successes = 0;
    double round_return = 0.0;
    double update_s = 0.0;

    // Gradient steps on the main thread; batches are normalised in place.
    auto run_updates = [&](int64_t n) {
      const auto t0 = Clock::now();
      for (int64_t k = 0; k < n; ++k) {
        s.buffer.Sample(s.update_rng, c.batch, &tb);
        if (c.normalize) {
          tb.obs = ((tb.obs.colwise() - s.norm.mean).array().colwise() * s.norm.inv_std.array()).matrix();
          tb.next_obs =
              ((tb.next_obs.colwise() - s.norm.mean).array().colwise() * s.norm.inv_std.array()).matrix();
        }
        const int64_t attempt = s.agent->updates() + s.agent->skipped_updates() + 1;
        if (run.inject_nan_every > 0 && attempt % run.inject_nan_every == 0) {
          tb.reward(0, 0) = std::numeric_limits<float>::quiet_NaN();
        }
        const SacStats st = s.agent->Update(tb, s.update_rng);
        if (st.skipped) {
          if (++skipped_in_a_row >= kMaxSkippedInARow) {
            throw std::runtime_error(
                std::to_string(kMaxSkippedInARow) + " updates in a row had a non-finite loss or "
                "gradient (round " + std::to_string(round) + "); the networks were left as they "
                "were" + (out_dir.empty() ? std::string() : "; the last checkpoint in '" + out_dir +
                "' can be resumed with --resume"));
          }
          continue;
        }
        skipped_in_a_row = 0;
        sum_critic += st.critic_loss;
        sum_actor += st.actor_loss;
        sum_alpha_loss += st.alpha_loss;
        sum_entropy += st.entropy;
        sum_q += st.q_mean;
        ++n_stats;
      }
      update_s += Since(t0);
    };

    // 3a. Student phase: lanes collect chunk k while the main thread runs chunk k-1's updates.
    const auto t_train = Clock::now();
    int64_t remaining = c.steps / c.rounds + (round == c.rounds ? c.steps % c.rounds : 0);
    int64_t pending = 0;
    std::vector<int> lane_steps(c.lanes);
    while (remaining > 0) {
      const int64_t total = std::min<int64_t>(static_cast<int64_t>(c.lanes) * c.chunk, remaining);
      for (int i = 0; i < c.lanes; ++i) {
        lane_steps[i] = static_cast<int>(total / c.lanes + (i < total % c.lanes ? 1 : 0));
      }
      CollectContext cx;
      cx.c = &c;
      cx.random = s.env_steps < c.warmup;
      cx.keep_states = retry;
      if (!cx.random && c.normalize && !s.norm_fitted) {
        s.norm = Normalizer::Fit(s.buffer.observations(), env0.num_options());
        s.norm.inv_std = s.norm.inv_std.cwiseMin(1.f / c.norm_min_std);
        s.norm_fitted = true;
      }
      rollout_actor.CopyFrom(s.agent->actor());
      cx.actor = &rollout_actor;
      cx.norm = &s.norm;
      cx.bank = &s.bank;
      auto collect = [&](int i, int) { Collect(s.lanes[i], lane_steps[i], cx); };
      pool.Launch(c.lanes, collect);
      run_updates(pending);
      pool.Wait();
      // Merge in lane order: the replay buffer, D_student, the finished episodes.
      for (Lane& l : s.lanes) {
        for (int t = 0; t < l.n; ++t) {
          const float* o = &l.obs[static_cast<size_t>(t) * obs_dim];
          const float* o2 = &l.next_obs[static_cast<size_t>(t) * obs_dim];
          const float* a = &l.act[static_cast<size_t>(t) * act_dim];
          if (!AllFinite(o, obs_dim) || !AllFinite(o2, obs_dim) || !AllFinite(a, act_dim) ||
              !std::isfinite(l.reward[t])) {
            ++s.nonfinite_transitions;
            continue;
          }
          s.buffer.Add(o, a, l.reward[t], o2, l.terminal[t] != 0, l.steps[t]);
        }
        for (int k = 0; k < l.n_visited; ++k) s.student.Offer(l.visited[k], s.bank_rng);
        for (const EpisodeEnd& e : l.ended) {
          ++row.train_episodes;
          round_return += e.ret;
          round_successes += e.success ? 1 : 0;
          round_bank_starts += e.from_bank ? 1 : 0;
          if (!e.from_bank) {
            ++initial_starts;
            initial_successes += e.success ? 1 : 0;
          } else if (e.start_tried > 0) {
            ++recovery_starts;
            recovery_successes += e.success ? 1 : 0;
          }
        }
      }
      const int64_t before = s.env_steps;
      s.env_steps += total;
      remaining -= total;
      pending = UpdatesDue(c, s.env_steps) - UpdatesDue(c, before);
    }
    run_updates(pending);
    row.time_train_s = Since(t_train);
    row.time_update_s = update_s;
    s.train_time_s += row.time_train_s;
    if (!s.agent->AllFinite()) {
      throw std::runtime_error("the networks became non-finite in round " + std::to_string(round) +
                               (out_dir.empty() ? std::string() : "; the last checkpoint in '" +
                               out_dir + "' can be resumed with --resume"));
    }

    // 3b. Validation on the task's own initial states (seed streams distinct from the test's).
    const auto t_eval = Clock::now();
    StudentNet current;
    current.task = c.task;
    current.num_options = env0.num_options();
    current.head = PolicyHead::kTanhGaussian;
    current.norm = s.norm;
    current.net = WeightsOnly(s.agent->actor());
    std::vector<EvalResult> groups(kEvalGroups);
    pool.Run(kEvalGroups, [&](int g, int slot) {
      EvalOptions eo2;
      eo2.episodes = c.val_episodes / kEvalGroups + (g < c.val_episodes % kEvalGroups ? 1 : 0);
      eo2.seed = Rng::Stream(val_seed, g).Next();
      if (eo2.episodes == 0) return;
      MlpStudentPolicy policy(current);
      groups[g] = Evaluate(*slot_env[slot], policy, eo2);
    });
    double successes = 0.0, returns = 0.0;
    for (const EvalResult& g : groups) {
      successes += g.success_rate * g.episodes;
      returns += g.mean_return * g.episodes;
      row.val_exploration_level = std::max(row.val_exploration_level, g.exploration_level);
    }
    row.val_success = successes / c.val_episodes;
    row.val_return = returns / c.val_episodes;
    row.time_eval_s = Since(t_eval);
    if (row.val_success > s.best_success ||
        (row.val_success == s.best_success && row.val_return > s.best_return)) {
      s.best_success = row.val_success;
      s.best_return = row.val_return;
      s.best_round = round;
      s.best_params = s.agent->actor().GetParams();
    }

    // 3c. ReTRy: the teacher from sampled student states; its successful rollouts join the bank.
    if (retry && round < c.rounds && !s.student.items.empty() && c.teacher_rollouts > 0) {
      const auto t0 = Clock::now();
      std::vector<const EnvSnapshot*> starts(c.teacher_rollouts);
      for (auto& p : starts) p = &s.student.Sample(s.bank_rng, c.bank_sampling == "by_level");
      std::vector<TeacherRollout> ro(c.teacher_rollouts);
      pool.Run(c.teacher_rollouts, [&](int i, int slot) {
        Env& e = *slot_env[slot];
        e.Restore(*starts[i]);
        RunTeacher(e, *teacher, c.state_stride, &ro[i]);
      });
      const int ok = AddSuccessfulRollouts(ro, &s);
      row.teacher_rollouts = c.teacher_rollouts;
      row.teacher_success = static_cast<double>(ok) / c.teacher_rollouts;
      row.time_teacher_s = Since(t0);
    }

    // 3d. The row.
    row.env_steps = s.env_steps;
    row.teacher_env_steps = s.teacher_env_steps;
    row.updates = s.agent->updates();
    if (n_stats > 0) {
      row.loss_critic = sum_critic / n_stats;
      row.loss_actor = sum_actor / n_stats;
      row.loss_alpha = sum_alpha_loss / n_stats;
      row.entropy = sum_entropy / n_stats;
      row.q_mean = sum_q / n_stats;
    }
    row.alpha = s.agent->alpha();
    if (row.train_episodes > 0) {
      row.train_return = round_return / row.train_episodes;
      row.train_success = static_cast<double>(round_successes) / row.train_episodes;
      row.train_bank_starts = static_cast<double>(round_bank_starts) / row.train_episodes;
    }
    if (initial_starts > 0) row.train_success_initial = static_cast<double>(initial_successes) / initial_starts;
    if (recovery_starts > 0) row.train_success_recovery = static_cast<double>(recovery_successes) / recovery_starts;
    row.bank_size = static_cast<int64_t>(s.bank.items.size());
    if (!s.bank.items.empty()) {  // states with at least one option tried: all but level 0
      const int64_t recovery = row.bank_size - s.bank.level_count[0];
      row.bank_recovery_share = static_cast<double>(recovery) / s.bank.items.size();
    }
    row.student_states = static_cast<int64_t>(s.student.items.size());
    row.skipped_updates = s.agent->skipped_updates();
    row.nonfinite_transitions = s.nonfinite_transitions;
    row.wall_time_s = s.elapsed_s + Since(t_start);
    s.rows.push_back(row);
    s.rounds_done = round;
    if (csv.is_open()) {
      WriteCsvRow(csv, row);
      csv.flush();
      WriteJsonAtomic(out_dir + "/progress.json",
                      {{"round", round},
                       {"rounds", c.rounds},
                       {"env_steps", s.env_steps},
                       {"fraction", static_cast<double>(s.env_steps) / (c.steps + 1.0)},
                       {"wall_time_s", row.wall_time_s},
                       {"val_success", row.val_success}});
    }
    char bank[384] = "";
    if (retry) {
      std::snprintf(bank, sizeof(bank), " (initial %.2f, recovery %.2f), bank %lld (by level %s; "
                    "student states %s), teacher success %.2f", row.train_success_initial,
                    row.train_success_recovery, static_cast<long long>(row.bank_size),
                    s.bank.LevelShares().c_str(), s.student.LevelShares().c_str(), row.teacher_success);
    }
    log("round %d/%d: %lld steps, val success %.2f return %.1f exploration %d (best %.2f, round "
        "%d), train success %.2f%s, alpha %.3g, skipped %lld, %.0f steps/s, %.0f s",
        round, c.rounds, static_cast<long long>(row.env_steps), row.val_success, row.val_return,
        row.val_exploration_level, s.best_success, s.best_round, row.train_success, bank,
        row.alpha, static_cast<long long>(row.skipped_updates - skipped_before),
        (c.steps / c.rounds) / std::max(1e-9, row.time_train_s), row.wall_time_s);

    // 3e. A checkpoint at the round boundary, when due.
    if (!out_dir.empty() && round < c.rounds && run.checkpoint_every_s >= 0.0 &&
        Since(last_checkpoint) >= run.checkpoint_every_s) {
      const auto t0 = Clock::now();
      WriteCheckpointFile(ckpt_path, SaveState(c, s, s.elapsed_s + Since(t_start)));
      last_checkpoint = Clock::now();
      ++checkpoints;
      log("checkpoint after round %d (%.1f s)", round, Since(t0));
      if (run.stop_after_checkpoints > 0 && checkpoints >= run.stop_after_checkpoints) {
        res.stopped = true;
        res.rows = s.rows;
        return res;
      }
    }
  }

  // 4. The best round's actor on the test episodes.
  StudentNet& student = res.student;
  student.task = c.task;
  student.num_options = env0.num_options();
  student.head = PolicyHead::kTanhGaussian;
  student.norm = s.norm;
  student.net = WeightsOnly(s.agent->actor());
  student.net.SetParams(s.best_params);
  {
    MlpStudentPolicy policy(student);
    EvalOptions test;
    test.episodes = c.eval_episodes;
    test.seed = c.eval_seed;
    res.test = Evaluate(env0, policy, test);
  }
  res.best_round = s.best_round;
  res.rows = s.rows;
  res.env_steps = s.env_steps;
  res.teacher_env_steps = s.teacher_env_steps;
  res.updates = s.agent->updates();
  res.train_time_s = s.train_time_s;
  if (!out_dir.empty()) {
    nlohmann::json j;
    j["task"] = c.task;
    j["method"] = c.method;
    j["policy"] = c.method;
    j["seed"] = c.seed;
    j["eval_seed"] = c.eval_seed;
    j["options"] = env0.num_options();
    j["best_round"] = res.best_round;
    j["best_val_success"] = s.best_success;
    j["train_env_steps"] = s.env_steps;
    j["teacher_env_steps"] = s.teacher_env_steps;
    j["updates"] = res.updates;
    j["skipped_updates"] = s.agent->skipped_updates();
    j["nonfinite_transitions"] = s.nonfinite_transitions;
    j["bank_size"] = s.bank.items.size();
    j["train_wall_time_s"] = s.elapsed_s + Since(t_start);
    j["train_steps_per_s"] = s.env_steps / std::max(1e-9, s.train_time_s);
    j.update(EvalToJson(res.test));
    SaveStudent(out_dir + "/policy.bin", student);
    WriteJsonAtomic(out_dir + "/final.json", j);
    WriteJsonAtomic(out_dir + "/progress.json", {{"fraction", 1.0}, {"done", true}});
    if (!run.keep_checkpoint) {
      std::error_code ec;
      std::filesystem::remove(ckpt_path, ec);
    }
  }
  return res;
}

}  // namespace critiq
