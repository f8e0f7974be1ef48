"""The search orders of a traced evaluation: in which order each episode tried the options, and
how its failures ended. Reads `build/evaluate ... --trace TR --trace-episodes 100` (the tried
flags are the last N columns of TR/student_obs.npy, N the option count).

    critiq-search-orders TR N

Prints one line per kind of failure, (context, the options tried in order, whether the student
stalled: every |action| < 0.2 over most of its last 50 steps) with its count, then the orders of
the successful episodes by count.
"""
import argparse
import collections
import os
import sys

import numpy as np


def episode_orders(trace, n):
    """[(context, order, success, stalled)] per episode, in episode order."""
    load = lambda name: np.load(os.path.join(trace, name + ".npy"), mmap_mode="r")
    flags, episode, context = load("student_obs")[:, -n:], load("episode"), load("context")
    success, action = load("success"), load("action")
    out = []
    for e in np.unique(episode):
        m = np.flatnonzero(episode == e)
        order = []
        for row in flags[m] > 0.5:
            order += [int(i) for i in np.flatnonzero(row) if i not in order]
        still = (np.abs(action[m[-50:]]).max(axis=1) < 0.2).mean() > 0.5
        out.append((int(context[m[0]]), tuple(order), bool(success[m].max() > 0.5), bool(still)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("trace", help="a folder written by evaluate --trace")
    ap.add_argument("options", type=int, help="the option count N")
    args = ap.parse_args(argv)
    rows = episode_orders(args.trace, args.options)
    fails = collections.Counter((c, o, s) for c, o, ok, s in rows if not ok)
    print(f"{len(rows)} episodes, {sum(fails.values())} failures")
    for (c, o, s), k in sorted(fails.items(), key=lambda x: -x[1]):
        print(f"  {k:3d} x object in {c}, tried {','.join(map(str, o)) or 'nothing'}{', stalled' if s else ''}")
    wins = collections.Counter(o for c, o, ok, s in rows if ok)
    print("successes by order tried before the object's: " +
          ", ".join(f"{','.join(map(str, o)) or '-'} {k}" for o, k in wins.most_common()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
