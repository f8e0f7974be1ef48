// build/retry_train: trains a student by reinforcement learning, plain SAC or ReTRy (SAC with
// resets to teacher recovery states), and writes a run folder (config.json, metrics.csv,
// final.json, policy.bin; checkpoint.bin while it runs). --resume DIR continues a killed run.
#include <algorithm>
#include <cstdio>
#include <set>
#include <string>
#include <vector>

#include "cli.h"
#include "retry.h"
#include "run_io.h"
#include "tasks.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Train a student by RL: SAC, or ReTRy (SAC resetting to teacher recovery states).");
  RetryConfig c;
  RunOptions run;
  std::string out, resume;
  bool overwrite = false, quiet = false;
  std::vector<std::string> tasks = TaskNames();
  tasks.push_back("pendulum");
  app.add_option("--task", c.task, "task")->check(CLI::IsMember(tasks));
  app.add_option("--method", c.method, "sac or retry");
  app.add_option("--seed", c.seed, "training seed")->capture_default_str();
  app.add_option("--out", out, "run folder");
  app.add_option("--resume", resume, "continue the run in this folder from its checkpoint (its settings are used)");
  app.add_option("--extend-rounds", run.extend_rounds, "with --resume: run to this many rounds of the same size (the numbers of a run started with that budget)")->check(CLI::Range(1, 1 << 20));
  app.add_option("--options", c.options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--horizon", c.horizon, "training episode horizon (0: the task's)")->capture_default_str();
  app.add_option("--models", c.models_dir, "models directory");
  // Budget and schedule.
  app.add_option("--steps", c.steps, "student env steps (the RL budget)")->capture_default_str();
  app.add_option("--rounds", c.rounds, "rounds = evaluation periods (validation, metrics row, teacher phase, checkpoint)")->capture_default_str();
  app.add_option("--lanes", c.lanes, "environments stepping the student side by side")->capture_default_str();
  app.add_option("--chunk", c.chunk, "steps per lane between update phases")->capture_default_str();
  app.add_option("--warmup", c.warmup, "first env steps with uniform random actions, no updates")->capture_default_str();
  app.add_option("--updates-per-step", c.updates_per_step, "gradient steps per env step")->capture_default_str();
  app.add_option("--batch", c.batch, "minibatch size")->capture_default_str();
  app.add_option("--n-step", c.n_step, "n-step returns (1: plain one-step TD targets)")->capture_default_str();
  app.add_option("--buffer", c.buffer, "replay capacity (transitions)")->capture_default_str();
  app.add_flag("--normalize,!--no-normalize", c.normalize, "normalise observations (default on)");
  app.add_option("--norm-min-std", c.norm_min_std, "floor on each fitted observation std")->capture_default_str();
  // SAC.
  app.add_option("--hidden", c.sac.hidden, "hidden sizes of the actor and of each critic")->delimiter(',')->capture_default_str();
  app.add_option("--actor-lr", c.sac.actor_lr, "actor Adam learning rate")->capture_default_str();
  app.add_option("--critic-lr", c.sac.critic_lr, "critic Adam learning rate")->capture_default_str();
  app.add_option("--alpha-lr", c.sac.alpha_lr, "log(alpha) Adam learning rate")->capture_default_str();
  app.add_option("--gamma", c.sac.gamma, "discount")->capture_default_str();
  app.add_option("--tau", c.sac.tau, "Polyak rate of the target critics")->capture_default_str();
  app.add_option("--init-alpha", c.sac.init_alpha, "initial entropy temperature")->capture_default_str();
  app.add_option("--target-entropy-per-dim", c.sac.target_entropy_per_dim, "target entropy = this x dim(A)")->capture_default_str();
  app.add_option("--log-std-min", c.sac.log_std_min, "actor log-std clamp, low")->capture_default_str();
  app.add_option("--log-std-max", c.sac.log_std_max, "actor log-std clamp, high")->capture_default_str();
  app.add_option("--q-max", c.sac.q_max, "clip soft Bellman targets to at most this, the task's largest return (default: no clip)");
  // ReTRy.
  app.add_option("--teacher-episodes", c.teacher_episodes, "initial bank: teacher episodes from the task's initial states")->capture_default_str();
  app.add_option("--teacher-rollouts", c.teacher_rollouts, "teacher rollouts from student states per round")->capture_default_str();
  app.add_option("--bank-size", c.bank_size, "D_teacher capacity (states)")->capture_default_str();
  app.add_option("--bank-replace", c.bank_replace, "a full bank replaces a uniformly chosen state, or keeps a reservoir sample")->check(CLI::IsMember({"uniform", "reservoir"}))->capture_default_str();
  app.add_option("--bank-sampling", c.bank_sampling, "resets and teacher starts draw states uniformly, or a level (options already tried) uniformly, then a state of it")->check(CLI::IsMember({"uniform", "by_level"}))->capture_default_str();
  app.add_flag("--student-from-initial,!--student-from-all", c.student_from_initial, "D_student only from episodes started at the task's initial states (default on)");
  app.add_option("--student-states", c.student_states, "D_student capacity (then random replacement)")->capture_default_str();
  app.add_option("--state-stride", c.state_stride, "every k-th episode state is offered to the banks")->capture_default_str();
  app.add_option("--reset-share", c.reset_share, "share of student episodes from the task's initial states")->capture_default_str();
  app.add_flag("--zero-velocities,!--no-zero-velocities", c.zero_velocities, "bank resets zero the velocities (default on)");
  // Evaluation.
  app.add_option("--val-episodes", c.val_episodes, "validation episodes per round")->capture_default_str();
  app.add_option("--eval-episodes", c.eval_episodes, "final test episodes")->capture_default_str();
  app.add_option("--eval-seed", c.eval_seed, "test episodes' seed (the same for every run)")->capture_default_str();
  // Execution.
  app.add_option("--threads", c.threads, "worker threads, this one included (results do not depend on it)")->capture_default_str();
  app.add_option("--checkpoint-every-s", run.checkpoint_every_s, "checkpoint at the first round end this long after the last (0: every round, < 0: never)")->capture_default_str();
  app.add_flag("--keep-checkpoint", run.keep_checkpoint, "keep checkpoint.bin after the run completes");
  app.add_option("--stop-after-checkpoints", run.stop_after_checkpoints, "test hook: stop after writing this many checkpoints")->group("");
  app.add_option("--inject-nan-every", run.inject_nan_every, "test hook: every n-th update gets a NaN reward")->group("");
  app.add_flag("--overwrite", overwrite, "replace a previous run's files in --out");
  app.add_flag("--quiet", quiet, "no progress lines");

  return RunMain(app, argc, argv, [&]() {
    run.progress = !quiet;
    if (!resume.empty()) {
      // The run's own settings come from its checkpoint; only execution flags may be given.
      const std::set<std::string> allowed = {"--resume", "--extend-rounds", "--threads", "--quiet", "--checkpoint-every-s",
                                             "--keep-checkpoint", "--stop-after-checkpoints", "--help"};
      for (const CLI::Option* o : app.get_options()) {
        if (o->count() > 0 && allowed.count(o->get_name()) == 0) {
          throw std::runtime_error(o->get_name() + " cannot be combined with --resume (the run's settings come from its checkpoint)");
        }
      }
      out = resume;
      run.resume = true;  // a missing, truncated or foreign checkpoint fails by name
    } else {
      if (run.extend_rounds > 0) throw std::runtime_error("--extend-rounds needs --resume DIR");
      for (const char* f : {"--task", "--method", "--out"}) {
        if (app.count(f) == 0) throw std::runtime_error(std::string(f) + " is required (or --resume DIR)");
      }
      Validate(c);
      MakeEnv(c.task, {c.options, c.horizon, c.models_dir});  // bad option counts and models fail here
      PrepareOutDir(out, {"config.json", "metrics.csv", "final.json", "policy.bin", "checkpoint.bin"}, overwrite);
    }
    const RetryResult r = TrainRetry(c, out, run);
    if (r.stopped) {
      std::printf("stopped after %d checkpoint(s) (--stop-after-checkpoints); continue with --resume %s\n",
                  run.stop_after_checkpoints, out.c_str());
      return 0;
    }
    const RetryConfig& rc = r.config;
    std::printf("%s %s seed=%llu: test success %.3f return %.2f over %d episodes, exploration %d, "
                "best round %d, %lld env steps (%.0f steps/s), %lld teacher steps -> %s\n",
                rc.task.c_str(), rc.method.c_str(), static_cast<unsigned long long>(rc.seed),
                r.test.success_rate, r.test.mean_return, r.test.episodes, r.test.exploration_level,
                r.best_round, static_cast<long long>(r.env_steps),
                r.env_steps / std::max(1e-9, r.train_time_s),
                static_cast<long long>(r.teacher_env_steps), out.c_str());
    return 0;
  });
}
