#include "eval/evaluate_job.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "io/files.h"
#include "io/npy.h"
#include "perturbation.h"
#include "policy/learned_teacher.h"
#include "policy/noisy_policy.h"
#include "tasks.h"

namespace critiq {

std::vector<int> ParseSearchOrder(const std::string& text, int num_options) {
  std::vector<int> order;
  std::stringstream in(text);
  std::string item;
  const std::string bad = "searcher order '" + text + "' must be a permutation of 0.." +
                          std::to_string(num_options - 1) + ", comma-separated";
  if (!text.empty() && text.back() == ',') throw std::runtime_error(bad);
  while (std::getline(in, item, ',')) {
    size_t used = 0;
    int v = -1;
    try {
      v = std::stoi(item, &used);
    } catch (const std::exception&) {
      throw std::runtime_error(bad);
    }
    if (used != item.size() || v < 0 || v >= num_options) throw std::runtime_error(bad);
    order.push_back(v);
  }
  std::vector<int> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  std::vector<int> identity(num_options);
  std::iota(identity.begin(), identity.end(), 0);
  if (sorted != identity) throw std::runtime_error(bad);
  return order;
}

std::unique_ptr<Policy> MakeNamedPolicy(const std::string& name, const Env& env, const Teacher& teacher) {
  if (name == "teacher") return std::make_unique<TeacherPolicy>(teacher);
  if (name == "random") return std::make_unique<RandomPolicy>(env.action_dim());
  if (name == "zero") return std::make_unique<ZeroPolicy>(env.action_dim());
  if (name == "searcher" || name.rfind("searcher:", 0) == 0) {
    if (env.num_options() == 0) throw std::runtime_error("--policy searcher: task " + std::string(env.name()) + " has no options");
    std::vector<int> order(env.num_options());
    std::iota(order.begin(), order.end(), 0);
    if (name != "searcher") order = ParseSearchOrder(name.substr(9), env.num_options());
    return std::make_unique<SearcherPolicy>(teacher, order);
  }
  return nullptr;
}

namespace {

bool IsNamedPolicy(const std::string& name) {
  return name == "teacher" || name == "random" || name == "zero" || name == "searcher" ||
         name.rfind("searcher:", 0) == 0;
}

// The student's trace: one CSV row per step of the first episodes.
class TraceWriter {
 public:
  TraceWriter(const std::string& path, int episodes, const Env& env) : path_(path), episodes_(episodes) {
    out_.open(path, std::ios::trunc);
    if (!out_) Fail();
    out_ << "episode,step,context,tried,reward,success,failure";
    for (int i = 0; i < env.action_dim(); ++i) out_ << ",action/" << i;
    for (int i = 0; i < env.student_obs_dim(); ++i) out_ << ",obs/" << i;
    out_ << "\n";
  }
  void OnStep(int ep, const Env& e, const float* a, const StepResult& sr) {
    if (ep >= episodes_) return;
    e.StudentObservation(&obs_);
    out_ << ep << ',' << e.steps() << ',' << e.context() << ',' << e.num_tried() << ',' << sr.reward << ','
         << sr.success << ',' << sr.failure;
    for (int i = 0; i < e.action_dim(); ++i) out_ << ',' << a[i];
    for (int i = 0; i < obs_.x.size(); ++i) out_ << ',' << obs_.x[i];
    out_ << '\n';
    if (sr.done()) Flush();  // a full disk fails at the episode's end, the episodes before it whole
  }
  void Flush() {
    out_.flush();
    if (!out_) Fail();
  }

 private:
  [[noreturn]] void Fail() const {
    throw std::runtime_error("cannot write '" + path_ + "': " + std::strerror(errno ? errno : EIO));
  }
  std::string path_;
  std::ofstream out_;
  int episodes_;
  StudentObs obs_;
};

// The trace as .npy arrays in a folder, one row per step of the first episodes; the views are
// the ones the policy read before acting (the clean ones: observation noise is not in them).
class NpyTrace {
 public:
  static const std::vector<std::string>& Files() {
    static const std::vector<std::string> f = {"episode.npy", "step.npy", "context.npy", "tried.npy",
                                                "reward.npy", "success.npy", "failure.npy", "action.npy",
                                                "student_obs.npy", "teacher_obs.npy"};
    return f;
  }
  NpyTrace(const std::string& dir, int episodes, bool overwrite) : dir_(dir), episodes_(episodes) {
    PrepareOutDir(dir, Files(), overwrite);
  }
  void OnReset(int ep, const Env& e) {
    if (ep < episodes_) Observe(e);
  }
  void OnStep(int ep, const Env& e, const float* a, const StepResult& sr) {
    if (ep >= episodes_) return;
    episode_.push_back(ep);
    step_.push_back(e.steps() - 1);
    context_.push_back(e.context());
    tried_.push_back(e.num_tried());
    reward_.push_back(sr.reward);
    success_.push_back(sr.success);
    failure_.push_back(sr.failure);
    action_.insert(action_.end(), a, a + e.action_dim());
    student_.insert(student_.end(), sobs_.x.data(), sobs_.x.data() + sobs_.x.size());
    teacher_.insert(teacher_.end(), tobs_.x.data(), tobs_.x.data() + tobs_.x.size());
    Observe(e);
  }
  void Write(const Env& env) const {
    const int64_t n = static_cast<int64_t>(episode_.size());
    WriteNpy(dir_ + "/episode.npy", episode_.data(), {n});
    WriteNpy(dir_ + "/step.npy", step_.data(), {n});
    WriteNpy(dir_ + "/context.npy", context_.data(), {n});
    WriteNpy(dir_ + "/tried.npy", tried_.data(), {n});
    WriteNpy(dir_ + "/reward.npy", reward_.data(), {n});
    WriteNpy(dir_ + "/success.npy", success_.data(), {n});
    WriteNpy(dir_ + "/failure.npy", failure_.data(), {n});
    WriteNpy(dir_ + "/action.npy", action_.data(), {n, env.action_dim()});
    WriteNpy(dir_ + "/student_obs.npy", student_.data(), {n, env.student_obs_dim()});
    WriteNpy(dir_ + "/teacher_obs.npy", teacher_.data(), {n, env.teacher_obs_dim()});
  }

 private:
  void Observe(const Env& e) {
    e.StudentObservation(&sobs_);
    e.TeacherObservation(&tobs_);
  }
  std::string dir_;
  int episodes_;
  StudentObs sobs_;
  TeacherObs tobs_;
  std::vector<int32_t> episode_, step_, context_, tried_;
  std::vector<double> reward_;
  std::vector<uint8_t> success_, failure_;
  std::vector<float> action_, student_, teacher_;
};

bool EndsWith(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

}  // namespace

nlohmann::json RunEvaluateJob(EvaluateJob job) {
  if (!job.out.empty()) PrepareOutDir(job.out, {"final.json"}, job.overwrite);
  const bool named = IsNamedPolicy(job.policy);
  StudentNet student;
  if (!named) {
    student = LoadStudent(job.policy);
    if (job.task.empty()) job.task = student.task;
    if (job.task != student.task) {
      throw std::runtime_error("'" + job.policy + "' was trained on " + student.task + ", not " + job.task);
    }
    if (job.options == 0) job.options = student.num_options;
  }
  if (job.task.empty()) throw std::runtime_error("--task is required with --policy " + job.policy);
  EnvOptions eo;
  eo.options = job.options;
  eo.models_dir = job.models;
  eo.student_flags = named || HasFlags(student.memory);
  std::unique_ptr<Env> env = MakeEnv(job.task, eo);
  std::unique_ptr<Teacher> teacher = MakeRunTeacher(job.teacher, job.task, *env);
  auto* mujoco_env = dynamic_cast<MujocoEnv*>(env.get());
  const Perturbation perturbation = job.perturb.empty() ? Perturbation() : ParsePerturbation(job.perturb, job.task);
  if (perturbation.ChangesModel()) {
    if (!mujoco_env) throw std::runtime_error("--perturb: task " + job.task + " has no MuJoCo model");
    perturbation.Apply(mujoco_env->mutable_model());
  }
  // A policy.bin trained on the teacher's view evaluates as a teacher does (what it reads, its noise).
  std::unique_ptr<Teacher> learned;
  if (!named && student.view == View::kTeacher) {
    CheckLearnedTeacher(student, job.policy, job.task, *env);
    learned = std::make_unique<LearnedTeacher>(std::move(student));
  }
  const Teacher& acting_teacher = learned ? *learned : *teacher;
  std::unique_ptr<Policy> policy =
      learned ? std::make_unique<TeacherPolicy>(*learned) : MakeNamedPolicy(job.policy, *env, *teacher);
  if (!policy) {
    if (student.num_options != env->num_options() || NetObsDim(student) != env->student_obs_dim() ||
        StudentNetPolicy(student).action_dim() != env->action_dim()) {
      throw std::runtime_error("'" + job.policy + "' was trained with " + std::to_string(student.num_options) +
                               " options; its shapes do not fit this task's " + std::to_string(env->num_options()));
    }
    policy = std::make_unique<StudentNetPolicy>(student);
  }
  // Observation noise: the same policy behind a wrapper that perturbs the view it reads.
  std::unique_ptr<Policy> noisy;
  if (perturbation.obs_noise > 0.0) {
    if (job.policy == "teacher" || learned) {
      noisy = std::make_unique<NoisyTeacherPolicy>(acting_teacher, perturbation.obs_noise);
    } else {
      noisy = std::make_unique<NoisyStudentPolicy>(dynamic_cast<StudentPolicy&>(*policy), perturbation.obs_noise);
    }
  }

  if (perturbation.random_starts > 0) {
    if (job.random_start_steps > 0) throw std::runtime_error("--random-start-steps and --perturb random_starts: give one");
    job.random_start_steps = static_cast<int>(perturbation.random_starts);
  }
  EvalOptions opt;
  opt.episodes = job.episodes;
  opt.seed = job.seed;
  opt.horizon = job.horizon;
  opt.random_start_steps = job.random_start_steps;
  opt.progress = job.progress;
  std::unique_ptr<EpisodeRecorder> recorder;
  if (!job.render.dir.empty()) {
    if (!mujoco_env) throw std::runtime_error("--render: task " + job.task + " has no MuJoCo scene");
    job.render.episodes = std::min(job.render.episodes, job.episodes);
    job.render.overwrite = job.overwrite;
    recorder = std::make_unique<EpisodeRecorder>(*mujoco_env, job.render);
    if (!recorder->encodes_mp4()) std::fprintf(stderr, "note: ffmpeg is not on PATH: PNG frames only, no MP4\n");
  }
  std::unique_ptr<TraceWriter> csv;
  std::unique_ptr<NpyTrace> npy;
  if (EndsWith(job.trace, ".csv")) csv = std::make_unique<TraceWriter>(job.trace, job.trace_episodes, *env);
  if (!job.trace.empty() && !csv) npy = std::make_unique<NpyTrace>(job.trace, job.trace_episodes, job.overwrite);
  opt.on_reset = [&](int ep, const Env& e) {
    if (recorder) recorder->OnReset(ep);
    if (npy) npy->OnReset(ep, e);
  };
  opt.on_step = [&](int ep, const Env& e, const float* a, const StepResult& sr) {
    if (recorder) recorder->OnStep(ep);
    if (csv) csv->OnStep(ep, e, a, sr);
    if (npy) npy->OnStep(ep, e, a, sr);
  };
  const EvalResult r = Evaluate(*env, noisy ? *noisy : *policy, opt);
  if (csv) csv->Flush();
  if (npy) npy->Write(*env);

  nlohmann::json j = FinalJson(job.task, job.policy, job.seed, std::nullopt, env->num_options(), r);
  j["horizon"] = job.horizon > 0 ? job.horizon : env->eval_horizon();
  j["random_start_steps"] = job.random_start_steps;
  if (!job.teacher.empty()) j["teacher"] = job.teacher;
  j["perturb"] = nlohmann::json::object();
  for (const auto& [key, value] : perturbation.Changed()) j["perturb"][key] = value;
  if (recorder && job.progress) {
    std::fprintf(stderr, "rendered %d frames to %s (%.1f ms render + %.1f ms PNG per frame)%s\n", recorder->frames(),
                 job.render.dir.c_str(), recorder->mean_render_ms(), recorder->mean_write_ms(),
                 recorder->encodes_mp4() ? ", an MP4 per episode" : "");
  }
  if (!job.out.empty()) WriteJsonAtomic(job.out + "/final.json", j);
  return j;
}

std::string SummaryLine(const nlohmann::json& j) {
  std::string perturb;
  for (const auto& [key, value] : j.at("perturb").items()) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%s%s=%g", perturb.empty() ? "" : ",", key.c_str(), value.get<double>());
    perturb += buf;
  }
  char line[512];
  std::snprintf(line, sizeof line,
                "%s %s seed=%llu episodes=%d success=%.3f return=%.2f length=%.1f exploration=%d diverged=%d "
                "steps/s=%.0f%s%s",
                j.at("task").get<std::string>().c_str(), j.at("policy").get<std::string>().c_str(),
                static_cast<unsigned long long>(j.at("seed").get<uint64_t>()), j.at("episodes").get<int>(),
                j.at("success_rate").get<double>(), j.at("mean_return").get<double>(),
                j.at("mean_length").get<double>(), j.at("exploration_level").get<int>(),
                j.at("diverged_episodes").get<int>(),
                j.at("env_steps").get<double>() / std::max(1e-9, j.at("wall_time_s").get<double>()),
                perturb.empty() ? "" : " perturb=", perturb.c_str());
  return line;
}

}  // namespace critiq
