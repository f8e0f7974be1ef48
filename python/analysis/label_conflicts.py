"""How much a task's features alone say about what a search has done, from a flag student's
CritiQ or DAgger dataset (the run folder's dataset/student_obs.npy and teacher_action.npy, whose
observations end with the task's tried flags). Each sampled pair gets its nearest pair, in
normalised features with the flags dropped, among the pairs whose flags differ. A pair is aliased
when that neighbour is within --radius, and conflicting when the teacher's actions at the two are
also more than --conflict apart: a label that a student of the features alone cannot fit, because
the same features ask for another action. Prints one markdown row per run folder.

    critiq-label-conflicts results/memory/drawer__critiq__0 results/memory/push__critiq__0
"""
import argparse
import json
import os
import sys

import numpy as np


def conflicts(obs, act, options, radius=0.25, conflict=0.5, samples=3000, seed=0):
    """(aliased share, conflicting share, mean action distance over the aliased) of `samples` pairs
    drawn without replacement (all of them when fewer)."""
    feat, flags = obs[:, :-options], obs[:, -options:]
    f = (feat - feat.mean(0)) / (feat.std(0) + 1e-6)
    key = (flags > 0.5).astype(np.int64) @ (1 << np.arange(options))
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(f), size=min(samples, len(f)), replace=False)
    aliased, gaps = 0, []
    for i in idx:
        other = np.flatnonzero(key != key[i])
        if other.size == 0:
            continue
        dist = np.linalg.norm(f[other] - f[i], axis=1)
        j = other[np.argmin(dist)]
        if dist.min() < radius:
            aliased += 1
            gaps.append(float(np.linalg.norm(act[j] - act[i])))
    gaps = np.array(gaps)
    n = len(idx)
    return aliased / n, float(np.sum(gaps > conflict)) / n, float(gaps.mean()) if gaps.size else 0.0


def read_run(folder):
    """(task, options, observations, teacher actions) of a run folder with its dataset."""
    with open(os.path.join(folder, "final.json")) as fh:
        final = json.load(fh)
    with open(os.path.join(folder, "config.json")) as fh:
        memory = json.load(fh).get("memory", "flags")
    if memory != "flags":
        raise ValueError(f"{folder}: memory {memory}: its observations have no flags to compare")
    d = os.path.join(folder, "dataset")
    return (final["task"], int(final["options"]), np.load(os.path.join(d, "student_obs.npy")),
            np.load(os.path.join(d, "teacher_action.npy")))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders of flag students with a dataset/")
    p.add_argument("--radius", type=float, default=0.25, help="aliased: a pair with other flags this close")
    p.add_argument("--conflict", type=float, default=0.5, help="conflicting: teacher actions this far apart")
    p.add_argument("--samples", type=int, default=3000, help="pairs drawn per run (seed 0)")
    args = p.parse_args(argv)
    print(f"| run | task | pairs | aliased (r < {args.radius:g}) | conflicting (actions > {args.conflict:g} apart) "
          "| action distance, aliased |")
    print("|---|---|---|---|---|---|")
    for folder in args.runs:
        try:
            task, options, obs, act = read_run(folder)
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"error: {e}")
        a, c, gap = conflicts(obs, act, options, args.radius, args.conflict, args.samples)
        print(f"| {os.path.basename(os.path.normpath(folder))} | {task} | {len(obs)} | {a:.2f} | {c:.2f} | {gap:.2f} |")


if __name__ == "__main__":
    main()
