// build/critiq_train: trains a student by BC, DAgger or CritiQ and writes a run folder
// (config.json, metrics.csv, final.json, policy.bin).
#include <cstdio>
#include <string>

#include "cli.h"
#include "imitation.h"
#include "run_io.h"
#include "tasks.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Train a student by imitation: BC, DAgger or CritiQ (critical state query).");
  ImitationConfig c;
  std::string out;
  bool overwrite = false, quiet = false;
  app.add_option("--task", c.task, "task")->required()->check(CLI::IsMember(TaskNames()));
  app.add_option("--method", c.method, "bc, dagger or critiq")->required();
  app.add_option("--seed", c.seed, "training seed")->capture_default_str();
  app.add_option("--out", out, "run folder")->required();
  app.add_option("--options", c.options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--models", c.models_dir, "models directory");
  app.add_option("--demos", c.demos, "teacher demonstrations for BC")->capture_default_str();
  app.add_option("--iterations", c.iterations, "DAgger / CritiQ iterations after BC")->capture_default_str();
  app.add_option("--rollouts", c.rollouts, "student episodes per iteration")->capture_default_str();
  app.add_option("--horizon", c.horizon, "steps per demonstration and rollout (0: the task's evaluation horizon)")->capture_default_str();
  app.add_option("--beta", c.beta, "DAgger: chance of executing the teacher's action")->capture_default_str();
  app.add_option("--kappa", c.kappa, "CritiQ: critical when G(s, pi(s)) < kappa, in (0, 1)")->capture_default_str();
  app.add_option("--lambda", c.lambda, "CritiQ: weight of -E_student[G] in the student's loss")->capture_default_str();
  app.add_option("--query", c.query, "CritiQ: 'state' labels critical states (Algorithm 1); 'rollout' aggregates the teacher's rollout from one (appendix)")->capture_default_str();
  app.add_option("--support-radius", c.support_radius, "CritiQ rollout: next state out of the data beyond this normalised distance")->capture_default_str();
  app.add_option("--hidden", c.hidden, "student hidden sizes")->delimiter(',')->capture_default_str();
  app.add_option("--activation", c.activation, "student hidden activation: relu or tanh")->capture_default_str();
  app.add_option("--lr", c.lr, "student Adam learning rate")->capture_default_str();
  app.add_option("--batch", c.batch, "minibatch size")->capture_default_str();
  app.add_option("--bc-steps", c.bc_steps, "gradient steps of the initial BC fit")->capture_default_str();
  app.add_option("--train-steps", c.train_steps, "gradient steps per iteration")->capture_default_str();
  app.add_flag("--retrain", c.retrain, "re-initialise the student every iteration");
  app.add_option("--disc-hidden", c.disc_hidden, "discriminator hidden sizes")->delimiter(',')->capture_default_str();
  app.add_option("--disc-lr", c.disc_lr, "discriminator Adam learning rate")->capture_default_str();
  app.add_option("--disc-steps", c.disc_steps, "discriminator gradient steps per iteration")->capture_default_str();
  app.add_option("--val-episodes", c.val_episodes, "validation episodes per iteration")->capture_default_str();
  app.add_option("--eval-episodes", c.eval_episodes, "final test episodes")->capture_default_str();
  app.add_option("--eval-seed", c.eval_seed, "test episodes' seed (the same for every run)")->capture_default_str();
  app.add_flag("--overwrite", overwrite, "replace a previous run's files in --out");
  app.add_flag("--quiet", quiet, "no progress lines");

  return RunMain(app, argc, argv, [&]() {
    c.progress = !quiet;
    Validate(c);
    MakeEnv(c.task, {c.options, 0, c.models_dir});  // bad option counts and models fail here
    PrepareOutDir(out, {"config.json", "metrics.csv", "final.json", "policy.bin"}, overwrite);
    const ImitationResult r = TrainImitation(c, out);
    std::printf("%s %s seed=%llu: test success %.3f over %d episodes, exploration %d, "
                "teacher queries %lld, dataset %lld, best iteration %d -> %s\n",
                c.task.c_str(), c.method.c_str(), static_cast<unsigned long long>(c.seed),
                r.test.success_rate, r.test.episodes, r.test.exploration_level,
                static_cast<long long>(r.teacher_queries), static_cast<long long>(r.dataset_size),
                r.best_iteration, out.c_str());
    return 0;
  });
}
