"""Compares two folders of run folders (scripts/compare_runs.sh): the numbers a run computes,
leaving out what a clock measures. Exits 1 and names every difference. A field or column that
only one side has (a format that gained one) is named, not a difference; policy.bin files whose
bytes differ are the same when their networks are (another format version of the same policy).

    critiq-compare-runs A B
"""
import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from .policy import Policy

TIMED = ("wall_time", "steps_per_s", "time/")


def timed(key):
    return any(t in key for t in TIMED)


def final(path):
    j = json.loads(path.read_text())
    # A policy evaluated from another run folder names it: compare the name within the folder.
    root = str(path.parent.parent) + "/"
    return {k: v.replace(root, "") if isinstance(v, str) else v for k, v in j.items() if not timed(k)}


def metrics(path):
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if not timed(k)} for r in rows]


def same_policy(pa, pb):
    """'=' (the same bytes), '= (format)' (the same network in another file format) or None."""
    if pa.read_bytes() == pb.read_bytes():
        return "="
    a, b = Policy(str(pa)), Policy(str(pb))
    fields = ("task", "head", "view", "num_options", "sizes")
    if any(getattr(a, f) != getattr(b, f) for f in fields):
        return None
    arrays = [(a.mean, b.mean), (a.inv_std, b.inv_std)]
    arrays += [(x, y) for la, lb in zip(a.layers, b.layers) for x, y in zip(la[:2], lb[:2])]
    same = all(np.array_equal(x, y) for x, y in arrays) and [l[2] for l in a.layers] == [l[2] for l in b.layers]
    return "= (format)" if same else None


def common(x, y, extra):
    """x and y on their shared keys (rows of dicts: keys of the first row); the others into extra."""
    rows_x, rows_y = (x, y) if isinstance(x, list) else ([x], [y])
    keys_x = set(rows_x[0]) if rows_x else set()
    keys_y = set(rows_y[0]) if rows_y else set()
    extra.update(keys_x ^ keys_y)
    keep = keys_x & keys_y
    pick = lambda rows: [{k: v for k, v in r.items() if k in keep} for r in rows]  # noqa: E731
    return pick(rows_x), pick(rows_y)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0] + " " + __doc__.split("\n")[1].strip())
    p.add_argument("a", help="a folder of run folders (scripts/compare_runs.sh run BUILD A)")
    p.add_argument("b", help="the other one")
    args = p.parse_args(argv)
    a, b = Path(args.a), Path(args.b)
    for d in (a, b):
        if not d.is_dir():
            p.error(f"no such folder '{d}'")
    def run_folders(d):  # not the runner's own (.damaged/: folders set aside)
        return {p.name for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")}

    diffs, runs = [], sorted(run_folders(a))
    missing = sorted(set(runs) ^ run_folders(b))
    diffs += [f"{m}: only in one folder" for m in missing]
    table = []
    for run in runs:
        pa, pb = a / run, b / run
        if not pb.is_dir():
            continue
        same = []
        for name, read in (("final.json", final), ("metrics.csv", metrics)):
            if (pa / name).exists():
                extra = set()
                ok = (pb / name).exists()
                if ok:
                    x, y = common(read(pa / name), read(pb / name), extra)
                    ok = x == y
                note = f" (only one has {', '.join(sorted(extra))})" if extra else ""
                same.append(f"{name} {'=' if ok else 'DIFFERS'}{note}")
                if not ok:
                    diffs.append(f"{run}/{name} differs")
        if (pa / "policy.bin").exists():
            verdict = same_policy(pa / "policy.bin", pb / "policy.bin") if (pb / "policy.bin").exists() else None
            same.append(f"policy.bin {verdict or 'DIFFERS'}")
            if verdict is None:
                diffs.append(f"{run}/policy.bin differs")
        sr = json.loads((pa / "final.json").read_text()).get("success_rate") if (pa / "final.json").exists() else "-"
        table.append(f"| {run} | {sr} | {', '.join(same)} |")
    print("| run | test success | before = after |\n|---|---|---|")
    print("\n".join(table))
    for d in diffs:
        print("DIFF:", d)
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
