"""Measures the realizable ceiling behind the horizon rule (docs/tasks.md): for every task and
option count, `build/evaluate --policy searcher:ORDER` over search orders (all of them up to 24,
else the natural, the reversed and 8 more) with a long horizon, and prints a markdown table of the
episode lengths the best and worst orders need next to the evaluation horizon the task uses.

    critiq-horizons [--tasks drawer,push,nav] [--seed 12345] [--jobs 2]
"""
import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

from critiq_retry import BUILD_HELP, build_dir, runs

OPTIONS = {"drawer": range(2, 6), "push": range(2, 6), "nav": range(2, 7)}


def orders(n):
    perms = list(itertools.permutations(range(n)))
    if len(perms) <= 24:
        return perms
    ident = tuple(range(n))
    rest = [p for p in perms[1:] if p != ident[::-1]]
    return [ident, ident[::-1]] + rest[::len(perms) // 10][:8]


def lengths(build, task, n, order, seed, episodes, folder):
    """Steps each episode needed to succeed (None: it did not, within 3,000 steps)."""
    o = ",".join(map(str, order))
    trace = os.path.join(folder, f"{task}_{n}_{o.replace(',', '')}.csv")
    subprocess.run([os.path.join(build, runs.EVALUATE), "--task", task, "--options", str(n), "--policy",
                    "searcher:" + o, "--seed", str(seed), "--episodes", str(episodes), "--horizon", "3000",
                    "--trace", trace, "--trace-episodes", str(episodes), "--quiet"],
                   check=True, stdout=subprocess.DEVNULL)
    ends = {}
    with open(trace) as f:
        for row in csv.DictReader(f):
            ends[int(row["episode"])] = (int(row["step"]), row["success"] == "1")
    os.remove(trace)
    return [length if ok else None for length, ok in (ends[e] for e in sorted(ends))]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="drawer,push,nav")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    args = p.parse_args(argv)
    jobs = [(t, n, o) for t in args.tasks.split(",") for n in OPTIONS[t] for o in orders(n)]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as ex:
        res = list(ex.map(lambda j: (j, lengths(args.build, j[0], j[1], j[2], args.seed, args.episodes, tmp)), jobs))
        horizon = {}
        for t in args.tasks.split(","):
            for n in OPTIONS[t]:
                d = os.path.join(tmp, f"h_{t}_{n}")
                subprocess.run([os.path.join(args.build, runs.EVALUATE), "--task", t, "--options", str(n),
                                "--episodes", "1", "--quiet", "--out", d], check=True, stdout=subprocess.DEVNULL)
                with open(os.path.join(d, "final.json")) as f:
                    horizon[(t, n)] = json.load(f)["horizon"]

    def success(ls, h):
        return sum(1 for x in ls if x is not None and x <= h) / len(ls)

    print(f"Searcher episodes on seed {args.seed} ({args.episodes} each), steps to success; success at the "
          "task's evaluation horizon.\n")
    print("| task | options | horizon | orders | best order | its longest episode | its success | "
          "worst order | its success |")
    print("|---|---|---|---|---|---|---|---|---|")
    for t in args.tasks.split(","):
        for n in OPTIONS[t]:
            rows = [(o, ls) for (tt, nn, o), ls in res if tt == t and nn == n]
            h = horizon[(t, n)]
            key = lambda r: (success(r[1], h), -max(x if x is not None else 10**9 for x in r[1]))
            best, worst = max(rows, key=key), min(rows, key=key)
            longest = max(x if x is not None else 10**9 for x in best[1])
            print(f"| {t} | {n} | {h} | {len(rows)} | {','.join(map(str, best[0]))} | {longest} | "
                  f"{success(best[1], h):.2f} | {','.join(map(str, worst[0]))} | {success(worst[1], h):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
