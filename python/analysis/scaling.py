"""Issue 14's scaling table, measured: ReTRy's env steps/s at each thread count and drawer count,
and CritiQ's wall time per drawer count, each from real runs of the binaries with their defaults.

    critiq-scaling [--threads 1,2] [--options 3,4,5] [--round-steps 20000]
        [--no-retry] [--no-critiq] [--build build] [--out DIR]

ReTRy runs `retry_train --task drawer --method retry` for three rounds of round-steps and times
the second (the first holds the warm-up's 5,000 update-free steps, the last has no teacher
phase): student env steps per wall second of the whole round (student phase with its updates,
validation, teacher phase), with the phases' seconds from metrics.csv. The runs at different
thread counts must give the same numbers (results never depend on the threads); the table says
whether their metrics.csv, clocks left out as compare_runs.py leaves them, are equal. CritiQ runs `critiq_train --task drawer
--method critiq` to its end (one thread) and reports its train wall time and time per phase.
Run it with nothing else on the machine: its figures are whole-process wall times.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from critiq_retry import BUILD_HELP, build_dir, compare_runs, runs
from critiq_retry.report import read_metrics


def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {p.returncode}):\n{p.stdout[-2000:]}")


def retry_round(build, options, threads, round_steps, out, seed):
    folder = os.path.join(out, f"retry_o{options}_t{threads}")
    run([os.path.join(build, runs.RETRY_TRAIN), "--task", "drawer", "--method", "retry", "--seed", str(seed),
         "--options", str(options), "--steps", str(3 * round_steps), "--rounds", "3", "--threads", str(threads),
         "--out", folder, "--quiet", "--overwrite"])
    m = read_metrics(os.path.join(folder, "metrics.csv"))
    wall = m["wall_time_s"][1] - m["wall_time_s"][0]
    env = m["env_steps"][1] - m["env_steps"][0]
    # updates run on this thread while the lanes collect: a part of the student phase, not a phase
    phases = {"student": m["time/train_s"][1], "of it updates": m["time/update_s"][1],
              "validation": m["time/eval_s"][1], "teacher": m["time/teacher_s"][1]}
    return {"options": options, "threads": threads, "steps_per_s": env / wall, "round_s": wall,
            "phases": phases, "rows": compare_runs.metrics(Path(folder) / "metrics.csv")}


def critiq_run(build, options, out, seed):
    folder = os.path.join(out, f"critiq_o{options}")
    run([os.path.join(build, runs.CRITIQ_TRAIN), "--task", "drawer", "--method", "critiq", "--seed", str(seed),
         "--options", str(options), "--threads", "1", "--out", folder, "--quiet", "--overwrite"])
    with open(os.path.join(folder, "final.json")) as f:
        final = json.load(f)
    m = read_metrics(os.path.join(folder, "metrics.csv"))
    phases = {k[len("time/"):-2]: float(v.sum()) for k, v in m.items() if k.startswith("time/")}
    return {"options": options, "wall_s": float(final["train_wall_time_s"]), "phases": phases,
            "success": float(final["success_rate"]), "queries": final.get("teacher_queries")}


def seconds(phases):
    return ", ".join(f"{k} {v:.0f} s" for k, v in phases.items())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", default="1,2", help="thread counts for ReTRy at the first drawer count")
    p.add_argument("--options", default="3,4,5", help="drawer counts")
    p.add_argument("--round-steps", type=int, default=20000, help="ReTRy steps per round (three rounds)")
    p.add_argument("--no-retry", action="store_true", help="CritiQ only")
    p.add_argument("--no-critiq", action="store_true", help="ReTRy only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    p.add_argument("--out", help="run folders (default: a temporary directory)")
    args = p.parse_args(argv)
    try:
        threads = [int(t) for t in args.threads.split(",")]
        options = [int(o) for o in args.options.split(",")]
    except ValueError:
        p.error("--threads and --options take comma-separated integers")
    if min(threads) < 1 or args.round_steps < 6000:
        p.error("--threads must be >= 1 and --round-steps >= 6000 (a first round past the warm-up)")
    out = args.out or tempfile.mkdtemp(prefix="scaling_")
    try:
        first = {}
        if not args.no_retry:
            print(f"ReTRy, drawer, {args.round_steps} steps per round, the second of three timed ({out})")
            print("| drawers | threads | env steps/s | round (s) | phases of the round | same numbers as the first thread count |")
            print("|---|---|---|---|---|---|")
        for o in ([] if args.no_retry else options):
            for t in (threads if o == options[0] else threads[:1]):
                r = retry_round(args.build, o, t, args.round_steps, out, args.seed)
                first.setdefault(o, r)
                same = "-" if r is first[o] else ("yes" if r["rows"] == first[o]["rows"] else "NO")
                print(f"| {o} | {t} | {r['steps_per_s']:.0f} | {r['round_s']:.1f} | "
                      f"{seconds(r['phases'])} | {same} |", flush=True)
        if not args.no_critiq:
            print("\nCritiQ, drawer, the defaults to the end, one thread")
            print("| drawers | wall time (min) | phases | test success | teacher queries |")
            print("|---|---|---|---|---|")
            for o in options:
                c = critiq_run(args.build, o, out, args.seed)
                print(f"| {o} | {c['wall_s'] / 60:.1f} | {seconds(c['phases'])} | "
                      f"{c['success']:.2f} | {c['queries']} |", flush=True)
    except (RuntimeError, OSError) as e:
        sys.stderr.write(f"scaling: {e}\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
