// build/evaluate: runs a policy for fixed-seed episodes on a task and writes DIR/final.json.
#include <cstdio>

#include "cli.h"
#include "eval/evaluate_job.h"
#include "tasks.h"

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Evaluate a policy on a search task (success over fixed-seed episodes).");
  EvaluateJob job;
  bool quiet = false;
  app.add_option("--task", job.task, "task (default: the one a policy.bin was trained for)")
      ->check(CLI::IsMember(TaskNames()));
  app.add_option("--policy", job.policy,
                 "teacher, searcher[:ORDER] (the teacher told only the tried flags: the first untried option "
                 "in ORDER, e.g. 2,0,1; the realizable ceiling), random, zero, or a policy.bin (a student's, or a "
                 "learned teacher's: it then reads the teacher's view)")
      ->capture_default_str();
  app.add_option("--teacher", job.teacher,
                 "a learned teacher's policy.bin (retry_train --method sac --view teacher) as the teacher of "
                 "--policy teacher and searcher (default: the task's scripted controller)");
  app.add_option("--episodes", job.episodes, "test episodes")->check(CLI::Range(1, 1000000))->capture_default_str();
  app.add_option("--seed", job.seed, "evaluation seed (contexts and start states)")->capture_default_str();
  app.add_option("--out", job.out, "output directory for final.json (none: print only)");
  app.add_option("--options", job.options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--horizon", job.horizon, "episode horizon (0: the task's evaluation horizon)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--random-start-steps", job.random_start_steps, "uniform random actions before the policy acts")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--models", job.models, "models directory (default: $CRITIQ_MODELS_DIR, else an installed tree's share/critiq_retry/models, else the source tree's)");
  app.add_option("--trace", job.trace,
                 "every step of the first episodes: DIR gets .npy arrays (both views before the action, action, "
                 "reward, flags, context, episode, step; np.load(..., mmap_mode='r')), FILE.csv a CSV");
  app.add_option("--trace-episodes", job.trace_episodes, "episodes in --trace")->capture_default_str();
  app.add_option("--perturb", job.perturb,
                 "changed dynamics, KEY=VALUE,...: factors drawer_friction, drawer_damping, block_mass, "
                 "block_friction, actuator_gain; obs_noise (std, absolute)");
  RecordOptions& rec = job.render;
  app.add_option("--render", rec.dir, "write PNG frames (and an MP4 per episode with ffmpeg) of the first episodes to DIR");
  app.add_option("--render-episodes", rec.episodes, "episodes to render")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--render-every", rec.every, "a frame every N steps")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--width", rec.width, "frame width (pixels)")->check(CLI::Range(1, 8192))->capture_default_str();
  app.add_option("--height", rec.height, "frame height (pixels)")->check(CLI::Range(1, 8192))->capture_default_str();
  app.add_flag("--overwrite", job.overwrite, "replace an existing final.json in --out (and frames in --render)");
  app.add_flag("--quiet", quiet, "no progress lines");

  return RunMain(app, argc, argv, [&]() {
    job.progress = !quiet;
    std::printf("%s\n", SummaryLine(RunEvaluateJob(job)).c_str());
    return 0;
  });
}
