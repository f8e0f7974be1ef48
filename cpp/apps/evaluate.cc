// build/evaluate: runs a policy for fixed-seed episodes on a task and writes DIR/final.json.
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>

#include "cli.h"
#include "evaluation.h"
#include "noisy_policy.h"
#include "perturbation.h"
#include "policy.h"
#include "recorder.h"
#include "run_io.h"
#include "student.h"
#include "tasks.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Evaluate a policy on a search task (success over fixed-seed episodes).");
  std::string task, policy_name = "teacher", out, models;
  int episodes = 100, options = 0, horizon = 0, random_start = 0;
  uint64_t seed = 0;
  bool overwrite = false, quiet = false;
  app.add_option("--task", task, "task (default: the one a policy.bin was trained for)")
      ->check(CLI::IsMember(TaskNames()));
  app.add_option("--policy", policy_name, "teacher, random, zero, or a student's policy.bin")
      ->capture_default_str();
  app.add_option("--episodes", episodes, "test episodes")->check(CLI::Range(1, 1000000))->capture_default_str();
  app.add_option("--seed", seed, "evaluation seed (contexts and start states)")->capture_default_str();
  app.add_option("--out", out, "output directory for final.json (none: print only)");
  app.add_option("--options", options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--horizon", horizon, "episode horizon (0: the task's evaluation horizon)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--random-start-steps", random_start, "uniform random actions before the policy acts")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--models", models, "models directory (default: $CRITIQ_MODELS_DIR or the source tree's)");
  std::string trace;
  int trace_episodes = 5;
  app.add_option("--trace", trace, "write a CSV of every step (student observation, action, reward) of the first episodes");
  app.add_option("--trace-episodes", trace_episodes, "episodes in --trace")->capture_default_str();
  std::string perturb;
  app.add_option("--perturb", perturb,
                 "changed dynamics, KEY=VALUE,...: factors drawer_friction, drawer_damping, block_mass, "
                 "block_friction, actuator_gain; obs_noise (std, absolute)");
  RecordOptions rec;
  app.add_option("--render", rec.dir, "write PNG frames (and an MP4 per episode with ffmpeg) of the first episodes to DIR");
  app.add_option("--render-episodes", rec.episodes, "episodes to render")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--render-every", rec.every, "a frame every N steps")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--width", rec.width, "frame width (pixels)")->check(CLI::Range(1, 8192))->capture_default_str();
  app.add_option("--height", rec.height, "frame height (pixels)")->check(CLI::Range(1, 8192))->capture_default_str();
  app.add_flag("--overwrite", overwrite, "replace an existing final.json in --out (and frames in --render)");
  app.add_flag("--quiet", quiet, "no progress lines");

  return RunMain(app, argc, argv, [&]() {
    if (!out.empty()) PrepareOutDir(out, {"final.json"}, overwrite);
    const bool builtin = policy_name == "teacher" || policy_name == "random" || policy_name == "zero";
    StudentNet student;
    if (!builtin) {
      student = LoadStudent(policy_name);
      if (task.empty()) task = student.task;
      if (task != student.task) {
        throw std::runtime_error("'" + policy_name + "' was trained on " + student.task + ", not " + task);
      }
      if (options == 0) options = student.num_options;
    }
    if (task.empty()) throw std::runtime_error("--task is required with --policy " + policy_name);
    EnvOptions eo;
    eo.options = options;
    eo.models_dir = models;
    std::unique_ptr<Env> env = MakeEnv(task, eo);
    std::unique_ptr<Teacher> teacher = MakeTeacher(task, env->num_options());
    auto* mujoco_env = dynamic_cast<MujocoEnv*>(env.get());
    const Perturbation perturbation = perturb.empty() ? Perturbation() : ParsePerturbation(perturb, task);
    if (perturbation.ChangesModel()) {
      if (!mujoco_env) throw std::runtime_error("--perturb: task " + task + " has no MuJoCo model");
      perturbation.Apply(mujoco_env->mutable_model());
    }
    std::unique_ptr<Policy> policy;
    if (policy_name == "teacher") policy = std::make_unique<TeacherPolicy>(*teacher);
    if (policy_name == "random") policy = std::make_unique<RandomPolicy>(env->action_dim());
    if (policy_name == "zero") policy = std::make_unique<ZeroPolicy>(env->action_dim());
    if (!builtin) {
      if (student.num_options != env->num_options() || student.net.input_dim() != env->student_obs_dim() ||
          MlpStudentPolicy(student).action_dim() != env->action_dim()) {
        throw std::runtime_error("'" + policy_name + "' was trained with " + std::to_string(student.num_options) +
                                 " options; its shapes do not fit this task's " + std::to_string(env->num_options()));
      }
      policy = std::make_unique<MlpStudentPolicy>(student);
    }
    // Observation noise: the same policy behind a wrapper that perturbs the view it reads.
    std::unique_ptr<Policy> noisy;
    if (perturbation.obs_noise > 0.0) {
      if (policy_name == "teacher") {
        noisy = std::make_unique<NoisyTeacherPolicy>(*teacher, perturbation.obs_noise);
      } else {
        noisy = std::make_unique<NoisyStudentPolicy>(dynamic_cast<StudentPolicy&>(*policy),
                                                     perturbation.obs_noise);
      }
    }

    EvalOptions opt;
    opt.episodes = episodes;
    opt.seed = seed;
    opt.horizon = horizon;
    opt.random_start_steps = random_start;
    opt.progress = !quiet;
    std::unique_ptr<EpisodeRecorder> recorder;
    if (!rec.dir.empty()) {
      if (!mujoco_env) throw std::runtime_error("--render: task " + task + " has no MuJoCo scene");
      rec.episodes = std::min(rec.episodes, episodes);
      rec.overwrite = overwrite;
      recorder = std::make_unique<EpisodeRecorder>(*mujoco_env, rec);
      if (!recorder->encodes_mp4()) std::fprintf(stderr, "note: ffmpeg is not on PATH: PNG frames only, no MP4\n");
      opt.on_reset = [&](int ep, const Env&) { recorder->OnReset(ep); };
    }
    std::ofstream trace_out;
    if (!trace.empty()) {
      trace_out.open(trace, std::ios::trunc);
      if (!trace_out) throw std::runtime_error("cannot write '" + trace + "'");
      trace_out << "episode,step,context,tried,reward,success,failure";
      for (int i = 0; i < env->action_dim(); ++i) trace_out << ",action/" << i;
      for (int i = 0; i < env->student_obs_dim(); ++i) trace_out << ",obs/" << i;
      trace_out << "\n";
    }
    opt.on_step = [&](int ep, const Env& e, const float* a, const StepResult& sr) {
      if (recorder) recorder->OnStep(ep);
      if (trace_out.is_open() && ep < trace_episodes) {
        StudentObs so;
        e.StudentObservation(&so);
        trace_out << ep << ',' << e.steps() << ',' << e.context() << ',' << e.num_tried() << ','
                  << sr.reward << ',' << sr.success << ',' << sr.failure;
        for (int i = 0; i < e.action_dim(); ++i) trace_out << ',' << a[i];
        for (int i = 0; i < so.x.size(); ++i) trace_out << ',' << so.x[i];
        trace_out << '\n';
      }
    };
    const EvalResult r = Evaluate(*env, noisy ? *noisy : *policy, opt);

    nlohmann::json j = FinalJson(task, policy_name, seed, std::nullopt, env->num_options(), r);
    j["horizon"] = horizon > 0 ? horizon : env->eval_horizon();
    j["random_start_steps"] = random_start;
    j["perturb"] = nlohmann::json::object();
    for (const auto& [key, value] : perturbation.Changed()) j["perturb"][key] = value;
    std::printf("%s %s seed=%llu episodes=%d success=%.3f return=%.2f length=%.1f "
                "exploration=%d diverged=%d steps/s=%.0f%s%s\n",
                task.c_str(), policy_name.c_str(), static_cast<unsigned long long>(seed),
                r.episodes, r.success_rate, r.mean_return, r.mean_length, r.exploration_level,
                r.diverged_episodes, r.env_steps / std::max(1e-9, r.wall_time_s),
                perturb.empty() ? "" : " perturb=", perturb.c_str());
    if (recorder && !quiet) {
      std::fprintf(stderr, "rendered %d frames to %s (%.1f ms render + %.1f ms PNG per frame)%s\n",
                   recorder->frames(), rec.dir.c_str(), recorder->mean_render_ms(),
                   recorder->mean_write_ms(), recorder->encodes_mp4() ? ", an MP4 per episode" : "");
    }
    if (!out.empty()) WriteJsonAtomic(out + "/final.json", j);
    return 0;
  });
}
