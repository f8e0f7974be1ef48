// build/evaluate: runs a policy for fixed-seed episodes on a task and writes DIR/final.json.
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>

#include "cli.h"
#include "evaluation.h"
#include "policy.h"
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
  app.add_flag("--overwrite", overwrite, "replace an existing final.json in --out");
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

    EvalOptions opt;
    opt.episodes = episodes;
    opt.seed = seed;
    opt.horizon = horizon;
    opt.random_start_steps = random_start;
    opt.progress = !quiet;
    std::ofstream trace_out;
    if (!trace.empty()) {
      trace_out.open(trace, std::ios::trunc);
      if (!trace_out) throw std::runtime_error("cannot write '" + trace + "'");
      trace_out << "episode,step,context,tried,reward,success,failure";
      for (int i = 0; i < env->action_dim(); ++i) trace_out << ",action/" << i;
      for (int i = 0; i < env->student_obs_dim(); ++i) trace_out << ",obs/" << i;
      trace_out << "\n";
      opt.on_step = [&](int ep, const Env& e, const float* a, const StepResult& sr) {
        if (ep >= trace_episodes) return;
        StudentObs so;
        e.StudentObservation(&so);
        trace_out << ep << ',' << e.steps() << ',' << e.context() << ',' << e.num_tried() << ','
                  << sr.reward << ',' << sr.success << ',' << sr.failure;
        for (int i = 0; i < e.action_dim(); ++i) trace_out << ',' << a[i];
        for (int i = 0; i < so.x.size(); ++i) trace_out << ',' << so.x[i];
        trace_out << '\n';
      };
    }
    const EvalResult r = Evaluate(*env, *policy, opt);

    nlohmann::json j;
    j["task"] = task;
    j["policy"] = policy_name;
    j["seed"] = seed;
    j["options"] = env->num_options();
    j["horizon"] = horizon > 0 ? horizon : env->eval_horizon();
    j["random_start_steps"] = random_start;
    j.update(EvalToJson(r));
    std::printf("%s %s seed=%llu episodes=%d success=%.3f return=%.2f length=%.1f "
                "exploration=%d diverged=%d steps/s=%.0f\n",
                task.c_str(), policy_name.c_str(), static_cast<unsigned long long>(seed),
                r.episodes, r.success_rate, r.mean_return, r.mean_length, r.exploration_level,
                r.diverged_episodes, r.env_steps / std::max(1e-9, r.wall_time_s));
    if (!out.empty()) WriteJsonAtomic(out + "/final.json", j);
    return 0;
  });
}
