"""Compares two folders of run folders (scripts/compare_runs.sh): the numbers a run computes,
leaving out what a clock measures. Exits 1 and names every difference.

    critiq-compare-runs A B
"""
import argparse
import csv
import json
import sys
from pathlib import Path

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
                ok = (pb / name).exists() and read(pa / name) == read(pb / name)
                same.append(f"{name} {'=' if ok else 'DIFFERS'}")
                if not ok:
                    diffs.append(f"{run}/{name} differs")
        if (pa / "policy.bin").exists():
            ok = (pb / "policy.bin").exists() and (pa / "policy.bin").read_bytes() == (pb / "policy.bin").read_bytes()
            same.append(f"policy.bin {'=' if ok else 'DIFFERS'}")
            if not ok:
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
