"""Launches critiq_train / retry_train runs as processes, a few at a time, one run folder each.

    critiq-sweep experiments/paper.toml [--jobs N] [--overwrite]

runs an experiment file (experiment.py: runs, evaluations, robustness, report). Without one:

    critiq-sweep --tasks drawer,push,nav --methods bc,dagger,critiq \
        --seeds 0,1,2 --out runs/sweep [--jobs N] [-- extra flags for every run]

A finished run is skipped when its config.json equals what the flags ask now, and refused
(named, nothing touched) when it differs, unless --overwrite; one with a checkpoint is resumed;
a finished one that is not whole is named, moved to OUT/.damaged/ and started again (as the
experiment runner does); anything else is (re)started. A failed run is reported with the tail of
its log and does not stop the others.
Progress comes from the live.bin (else progress.json) each binary keeps in its run folder.

This is the command (critiq-sweep); the planner it runs an experiment file with is
experiment.py, the runs and their commands are runs.py's.
"""
import argparse
import os
import shlex
import sys
import time

from critiq_retry import BUILD_HELP, build_dir, experiment, progress, runs
from critiq_retry.local_backend import run_parallel
from critiq_retry.runs import IMITATION, RL, run_name


def command(build, task, method, seed, folder, extra, imitation_flags, rl_flags):
    checkpoint = os.path.join(folder, runs.CHECKPOINT)
    if method in RL and os.path.exists(checkpoint):
        # The run's settings come from its checkpoint: only the flags it takes beside --resume.
        flags, keep = shlex.split(rl_flags), []
        for i, f in enumerate(flags[:-1]):
            if f in runs.RESUME_FLAGS:
                keep += [f, flags[i + 1]]
        return [os.path.join(build, runs.RETRY_TRAIN), "--resume", folder, "--quiet"] + keep
    if method in IMITATION:
        cmd = [os.path.join(build, runs.CRITIQ_TRAIN), "--task", task, "--method", method]
        cmd += shlex.split(imitation_flags)
    elif method in RL:
        cmd = [os.path.join(build, runs.RETRY_TRAIN), "--task", task, "--method", method]
        cmd += shlex.split(rl_flags)
    else:
        raise ValueError(f"unknown method '{method}'")
    cmd += ["--seed", str(seed), "--out", folder, "--quiet", "--overwrite"]
    return cmd + list(extra)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0].endswith(".toml"):  # an experiment file: experiment.py runs it
        return experiment.main(argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                epilog="With an experiment file first (EXPERIMENT.toml), the flags are "
                                       "critiq-experiment's (critiq-sweep EXPERIMENT.toml --help).")
    p.add_argument("--tasks", default="drawer,push,nav")
    p.add_argument("--methods", default="bc,dagger,critiq,sac,retry")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--out", required=True, help="sweep folder (one run folder per run inside)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at a time")
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    p.add_argument("--imitation-flags", default="", help="extra flags for critiq_train only")
    p.add_argument("--rl-flags", default="", help="extra flags for retry_train only")
    p.add_argument("--overwrite", action="store_true",
                   help="rerun finished runs whose config.json differs from what the flags ask")
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    methods = [m for m in args.methods.split(",") if m]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    for m in methods:
        if m not in IMITATION + RL:
            p.error(f"unknown method '{m}' (expected {', '.join(sorted(IMITATION + RL))})")
    if args.jobs < 1:
        p.error("--jobs must be >= 1")
    os.makedirs(args.out, exist_ok=True)

    items = [(task, method, seed, os.path.join(args.out, run_name(task, method, seed)))
             for task in tasks for method in methods for seed in seeds]
    todo, skipped, refused, damaged = experiment.plan_sweep(items, lambda item: command(
        args.build, *item, extra, args.imitation_flags, args.rl_flags), args.overwrite)
    if refused:
        sys.stderr.write("sweep: refused, these finished runs hold other settings than the flags ask "
                         "(--overwrite reruns them):\n" + "".join(f"  {r}\n" for r in refused))
        return 2
    held = experiment.set_aside(args.out, damaged)
    todo = [item for item in todo if item[-1] not in held]
    total = len(todo)
    if skipped:
        sys.stderr.write(f"sweep: {skipped} runs already done, skipped\n")
    started = time.time()
    failures, done, logs = [], [0], {}

    def start(item):
        task, method, seed, folder = item
        os.makedirs(folder, exist_ok=True)
        cmd = command(args.build, task, method, seed, folder, extra, args.imitation_flags,
                      args.rl_flags)
        try:
            proc, log = runs.start_job(cmd, folder)
        except OSError as e:
            with open(os.path.join(folder, runs.LOG), "a") as log:
                log.write(f"cannot start: {e}\n")
            raise
        logs[folder] = log
        return proc

    def finish(item, proc, error):
        folder = item[3]
        done[0] += 1
        if error is not None:
            failures.append((folder, f"cannot start: {error}"))
            return
        logs.pop(folder).close()
        problem = experiment.damage(folder) if proc.returncode == 0 else None  # finished means whole
        if proc.returncode != 0 or not runs.finished(folder) or problem:
            tail = runs.log_tail(folder, 15, missing="(no log)")
            failures.append((folder, f"finished, but damaged ({problem})\n{tail}" if problem else tail))
            sys.stderr.write(f"\nsweep: {os.path.basename(folder)} failed (exit "
                             f"{proc.returncode}):\n{failures[-1][1]}\n")

    def tick(running, changed):
        progress.draw(done[0], total, [progress.read_fraction(item[3]) for item in running], len(failures),
                      started, force=changed)

    run_parallel(todo, args.jobs, start, finish, tick, poll_s=0.5)
    sys.stderr.write("\n")
    minutes = (time.time() - started) / 60
    print(f"sweep: {total - len(failures)}/{total} runs finished, {skipped} skipped, "
          f"{len(failures)} failed, {minutes:.1f} min")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
