"""Launches critiq_train / retry_train runs as processes, a few at a time, one run folder each.

    critiq-sweep experiments/paper.toml [--jobs N] [--overwrite]

runs an experiment file (experiment.py: runs, evaluations, robustness, report). Without one:

    critiq-sweep --tasks drawer,push,nav --methods bc,dagger,critiq \
        --seeds 0,1,2 --out runs/sweep [--jobs N] [-- extra flags for every run]

A finished run is skipped when its config.json equals what the flags ask now, and refused
(named, nothing touched) when it differs, unless --overwrite; one with a checkpoint is resumed;
anything else is (re)started. A failed run is reported with the tail of its log and does not stop the others.
Progress comes from the progress.json each binary keeps in its run folder.
"""
import argparse
import json
import os
import shlex
import subprocess
import sys
import time

from critiq_retry import BUILD_HELP, build_dir, live
from critiq_retry.procs import run_parallel

IMITATION = {"bc", "dagger", "critiq"}
RL = {"sac", "retry"}


def run_name(task, method, seed):
    return f"{task}__{method}__{seed}"


# The flags retry_train takes beside --resume (the run's settings come from its checkpoint).
EXECUTION_FLAGS = {"--threads", "--checkpoint-every-s"}


def command(build, task, method, seed, folder, extra, imitation_flags, rl_flags):
    checkpoint = os.path.join(folder, "checkpoint.bin")
    if method in RL and os.path.exists(checkpoint):
        flags, keep = shlex.split(rl_flags), []
        for i, f in enumerate(flags[:-1]):
            if f in EXECUTION_FLAGS:
                keep += [f, flags[i + 1]]
        return [os.path.join(build, "retry_train"), "--resume", folder, "--quiet"] + keep
    if method in IMITATION:
        cmd = [os.path.join(build, "critiq_train"), "--task", task, "--method", method]
        cmd += shlex.split(imitation_flags)
    elif method in RL:
        cmd = [os.path.join(build, "retry_train"), "--task", task, "--method", method]
        cmd += shlex.split(rl_flags)
    else:
        raise ValueError(f"unknown method '{method}'")
    cmd += ["--seed", str(seed), "--out", folder, "--quiet", "--overwrite"]
    return cmd + list(extra)


def read_fraction(folder):
    """The run's progress: its live.bin (updated every chunk of steps), else progress.json."""
    try:
        r = live.read(folder)
        if r is not None:
            return float(r.counters["fraction"])
    except (OSError, ValueError):
        pass
    try:
        with open(os.path.join(folder, "progress.json")) as f:
            return float(json.load(f).get("fraction", 0.0))
    except (OSError, ValueError, TypeError):
        return 0.0


def tail(path, lines=15):
    try:
        with open(path, errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError:
        return "(no log)"


_last_draw = [0.0]


def draw(done, total, fractions, failed, started, force=False):
    # A live bar on a terminal; into a log, a line every 30 s.
    tty = sys.stderr.isatty()
    if not tty and not force and time.time() - _last_draw[0] < 30:
        return
    _last_draw[0] = time.time()
    frac = (done + sum(fractions)) / max(total, 1)
    width = 30
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    elapsed = time.time() - started
    msg = (f"\r[{bar}] {100 * frac:5.1f}%  {done}/{total} runs done, {len(fractions)} running,"
           f" {failed} failed, {elapsed / 60:.1f} min")
    sys.stderr.write(msg if tty else msg[1:] + "\n")
    sys.stderr.flush()


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0].endswith(".toml"):  # an experiment file: experiment.py runs it
        from critiq_retry import experiment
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
        if m not in IMITATION | RL:
            p.error(f"unknown method '{m}' (expected {', '.join(sorted(IMITATION | RL))})")
    if args.jobs < 1:
        p.error("--jobs must be >= 1")
    os.makedirs(args.out, exist_ok=True)

    from critiq_retry import experiment
    todo, skipped, refused = [], 0, []
    for task in tasks:
        for method in methods:
            for seed in seeds:
                folder = os.path.join(args.out, run_name(task, method, seed))
                if os.path.exists(os.path.join(folder, "final.json")):
                    # Done only if it ran what is asked now: its config.json against --print-config.
                    cmd = command(args.build, task, method, seed, folder, extra, args.imitation_flags,
                                  args.rl_flags)
                    try:
                        want = experiment.expected_config(cmd)
                        have = experiment.expected_config([cmd[0], "--config", os.path.join(folder, "config.json")])
                        diff = experiment.config_difference(have, want)
                    except experiment.ExperimentError as e:
                        diff = [str(e)]
                    if not diff:
                        skipped += 1
                        continue
                    if not args.overwrite:
                        refused.append(f"{os.path.basename(folder)}: {'; '.join(diff)}")
                        continue
                todo.append((task, method, seed, folder))
    if refused:
        sys.stderr.write("sweep: refused, these finished runs hold other settings than the flags ask "
                         "(--overwrite reruns them):\n" + "".join(f"  {r}\n" for r in refused))
        return 2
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
        log = experiment.open_log(folder, cmd)
        try:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        except OSError as e:
            log.write(f"cannot start: {e}\n")
            log.close()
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
        if proc.returncode != 0 or not os.path.exists(os.path.join(folder, "final.json")):
            failures.append((folder, tail(os.path.join(folder, "log.txt"))))
            sys.stderr.write(f"\nsweep: {os.path.basename(folder)} failed (exit "
                             f"{proc.returncode}):\n{failures[-1][1]}\n")

    def tick(running, changed):
        draw(done[0], total, [read_fraction(item[3]) for item in running], len(failures), started,
             force=changed)

    run_parallel(todo, args.jobs, start, finish, tick, poll_s=0.5)
    sys.stderr.write("\n")
    minutes = (time.time() - started) / 60
    print(f"sweep: {total - len(failures)}/{total} runs finished, {skipped} skipped, "
          f"{len(failures)} failed, {minutes:.1f} min")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
