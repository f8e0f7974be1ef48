"""Live progress of runs from their live.bin files: a progress bar with ETA per run (tqdm) and,
with --plot, learning curves redrawn as they grow.

    critiq-watch RUN_OR_SWEEP_DIR... [--interval 2] [--plot curves.png] [--once]

A directory with a live.bin is a run; any other directory is searched one level down (a sweep
or an experiment's results/<name>/). It returns when no run is running any more.
"""
import argparse
import os
import sys
import time

from critiq_retry import live


def runs_in(paths):
    found = []
    for p in paths:
        if os.path.exists(os.path.join(p, "live.bin")):
            found.append(p)
        elif os.path.isdir(p):
            found += sorted(os.path.join(p, d) for d in os.listdir(p)
                            if os.path.exists(os.path.join(p, d, "live.bin")))
    return found


def describe(r):
    c = r.counters
    last = ""
    if len(r.rows) and "eval/val_success" in r.columns:
        last = f" val {r.column('eval/val_success')[-1]:.2f}"
    return f"{c['env_steps'] / 1000:.0f}k steps{last} [{r.state}]"


def plot(runs, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for folder, r in runs:
        if r is None or not len(r.rows) or "eval/val_success" not in r.columns:
            continue
        ax.plot(r.column("env_steps"), r.column("eval/val_success"), marker=".", label=os.path.basename(folder))
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation success")
    ax.set_ylim(-0.02, 1.02)
    if ax.lines:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=100)
    os.replace(path + ".tmp.png", path)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dirs", nargs="+")
    p.add_argument("--interval", type=float, default=2.0, help="seconds between redraws")
    p.add_argument("--plot", help="redraw the learning curves into this PNG")
    p.add_argument("--once", action="store_true", help="one look, then exit")
    args = p.parse_args(argv)
    from tqdm import tqdm
    folders = runs_in(args.dirs)
    if not folders:
        p.error("no live.bin in " + ", ".join(args.dirs))
    bars = {f: tqdm(total=1000, desc=os.path.basename(f)[:40].ljust(40), position=i, leave=True,
                    bar_format="{desc} {bar} {percentage:3.0f}% {elapsed}<{remaining} {postfix}")
            for i, f in enumerate(folders)}
    while True:
        states = []
        seen = []
        for f in folders:
            try:
                r = live.read(f)
            except live.LiveFileError as e:
                bars[f].set_postfix_str(str(e)[:60])
                continue
            seen.append((f, r))
            if r is None:
                continue
            states.append(r.state)
            bars[f].n = int(1000 * min(1.0, r.counters["fraction"]))
            bars[f].set_postfix_str(describe(r), refresh=False)
            bars[f].refresh()
        if args.plot:
            plot(seen, args.plot)
        if args.once or "running" not in states:
            break
        time.sleep(args.interval)
    for b in bars.values():
        b.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
