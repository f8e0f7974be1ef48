#!/usr/bin/env python3
"""Evaluates every trained policy of a sweep under changed dynamics (our stand-in for the paper's
real-robot test): `build/evaluate --policy RUN/policy.bin --perturb KEY=VALUE` per perturbation,
into RUN/robust/<label>/final.json, a few processes at a time.

    python3 python/analysis/robustness.py runs/sweep [--jobs N] [--episodes 100] [--reeval]
                                          [--reeval-only]

The test episodes are the run's own (its final.json's eval_seed). With --reeval it also evaluates
each policy unchanged into RUN/reeval/final.json, for the fields a run's own final.json predates
(success by options tried, say). An evaluation whose final.json exists is skipped; a failed one is
reported with its error and does not stop the others. report.py turns the results into a table.
"""
import argparse
import json
import os
import subprocess
import sys
import time

from procs import run_parallel

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Per task: changes the teacher mostly shrugs off (README, "Teacher under changed dynamics").
PERTURBATIONS = {
    "drawer": ["drawer_friction=4", "actuator_gain=0.5", "obs_noise=0.0025"],
    "push": ["block_mass=4", "block_friction=5", "obs_noise=0.005"],
    "nav": ["obs_noise=0.3"],
    "coin": ["obs_noise=0.05"],
}


def label(spec):
    """A folder name for a perturbation spec: drawer_friction=4 -> drawer_friction_4."""
    return spec.replace("=", "_").replace(",", "+")


def jobs_for(sweep, episodes, build, reeval=False, perturb=True):
    todo = []
    for name in sorted(os.listdir(sweep)):
        folder = os.path.join(sweep, name)
        parts = name.split("__")
        policy = os.path.join(folder, "policy.bin")
        if len(parts) != 3 or not os.path.isfile(policy):
            continue
        try:
            with open(os.path.join(folder, "final.json")) as f:
                eval_seed = int(json.load(f).get("eval_seed", 12345))
        except (OSError, ValueError, TypeError):
            continue  # an unfinished run
        specs = ([None] if reeval else []) + (PERTURBATIONS.get(parts[0], []) if perturb else [])
        for spec in specs:
            sub = "reeval" if spec is None else os.path.join("robust", label(spec))
            out = os.path.join(folder, sub)
            if os.path.exists(os.path.join(out, "final.json")):
                continue
            cmd = [os.path.join(build, "evaluate"), "--policy", policy,
                   "--episodes", str(episodes), "--seed", str(eval_seed), "--out", out,
                   "--overwrite"] + ([] if spec is None else ["--perturb", spec])
            todo.append((f"{name} {spec or 'unchanged'}", cmd))
    return todo


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep", help="folder of <task>__<method>__<seed> run folders")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="evaluations at a time")
    p.add_argument("--episodes", type=int, default=100, help="test episodes per evaluation")
    p.add_argument("--build", default=os.path.join(ROOT, "build"), help="where the binaries are")
    p.add_argument("--reeval", action="store_true",
                   help="also evaluate each policy unchanged, into RUN/reeval")
    p.add_argument("--reeval-only", action="store_true",
                   help="only the unchanged evaluation (--reeval without the perturbations)")
    args = p.parse_args(argv)
    if not os.path.isdir(args.sweep):
        p.error(f"no such sweep folder '{args.sweep}'")
    if args.jobs < 1 or args.episodes < 1:
        p.error("--jobs and --episodes must be >= 1")
    todo = jobs_for(args.sweep, args.episodes, args.build, args.reeval or args.reeval_only,
                    perturb=not args.reeval_only)
    started, done, failed = time.time(), [0], []
    total = len(todo)

    def start(job):
        return subprocess.Popen(job[1], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)

    def finish(job, proc, error):
        done[0] += 1
        if error is not None:
            failed.append(f"{job[0]}: cannot start: {error}")
        elif proc.returncode != 0:
            err = proc.stderr.read().strip().splitlines()
            failed.append(f"{job[0]}: exit {proc.returncode}: {err[-1] if err else ''}")
        if error is not None or proc.returncode != 0:
            sys.stderr.write(f"robustness: {failed[-1]}\n")
        sys.stderr.write(f"robustness: {done[0]}/{total} evaluations, "
                         f"{(time.time() - started) / 60:.1f} min\n")

    run_parallel(todo, args.jobs, start, finish)
    print(f"robustness: {total - len(failed)}/{total} evaluations done, {len(failed)} failed, "
          f"{(time.time() - started) / 60:.1f} min")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
