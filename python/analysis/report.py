"""Figures and a markdown table from a sweep's run folders (reads only their CSV / JSON files).

    critiq-report runs/sweep --out runs/sweep/report

A run folder with a missing or malformed final.json, or a truncated metrics.csv, is reported by
name and skipped (its curves only, when just the CSV is bad).
"""
import argparse
import csv
import json
import math
import os
import sys

import numpy as np

METHOD_ORDER = ["bc", "dagger", "critiq", "sac", "retry", "critiq+retry"]


def ci95(values):
    """Mean and half-width of the two-sided 95% Student-t interval (None for a single value:
    one seed says nothing about the spread)."""
    from scipy.stats import t as student_t
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return float(v.mean()), None
    q = float(student_t.ppf(0.975, len(v) - 1))
    return float(v.mean()), float(q * v.std(ddof=1) / math.sqrt(len(v)))


def show(mean, half):
    """'0.82 ± 0.18', or '0.82' without an interval."""
    return f"{mean:.2f}" if half is None else f"{mean:.2f} ± {half:.2f}"


def read_metrics(path):
    """metrics.csv as a dict of float columns; raises ValueError when truncated or malformed."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError("empty")
    header = rows[0]
    data = {h: [] for h in header}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"line {i} has {len(row)} fields, the header {len(header)}")
        for h, x in zip(header, row):
            data[h].append(float(x))
    return {h: np.asarray(v) for h, v in data.items()}


def read_robust(folder, name, warn):
    """Success under each perturbation (robustness.py's RUN/robust/<label>/final.json)."""
    out = {}
    root = os.path.join(folder, "robust")
    if not os.path.isdir(root):
        return out
    for lab in sorted(os.listdir(root)):
        try:
            with open(os.path.join(root, lab, "final.json")) as f:
                out[lab] = float(json.load(f)["success_rate"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            warn(f"{name}: robust/{lab} unreadable ({type(e).__name__}); skipped")
    return out


def robustness_table(runs):
    """Mean success over seeds under each perturbation, per task and method ('' if none)."""
    lines = []
    for t in sorted({r["task"] for r in runs}):
        labels = sorted({lab for r in runs if r["task"] == t for lab in r["robust"]})
        if not labels:
            continue
        lines += [f"**{t}** (success, mean over seeds; nominal = the test episodes unchanged)", "",
                  "| method | seeds | nominal | " + " | ".join(labels) + " |",
                  "|---|---|---|" + "---|" * len(labels)]
        for m in ordered({r["method"] for r in runs if r["task"] == t}):
            rs = [r for r in runs if r["task"] == t and r["method"] == m]
            cells = []
            for lab in labels:
                v = [r["robust"][lab] for r in rs if lab in r["robust"]]
                cells.append(f"{np.mean(v):.2f}" if len(v) == len(rs) else
                             (f"{np.mean(v):.2f} ({len(v)} seeds)" if v else "-"))
            nominal = np.mean([r["final"]["success_rate"] for r in rs])
            lines.append(f"| {m} | {len(rs)} | {nominal:.2f} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def load_runs(sweep, warn):
    runs = []
    for name in sorted(os.listdir(sweep)):
        folder = os.path.join(sweep, name)
        parts = name.split("__")
        if not os.path.isdir(folder) or len(parts) != 3:
            continue
        task, method, seed = parts
        if not os.path.exists(os.path.join(folder, "final.json")):
            sys.stderr.write(f"report: {name}: not finished (no final.json); skipped\n")
            continue
        try:
            with open(os.path.join(folder, "final.json")) as f:
                final = json.load(f)
            float(final["success_rate"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            warn(f"{name}: no usable final.json ({type(e).__name__}: {e}); skipped")
            continue
        metrics = None
        path = os.path.join(folder, "metrics.csv")
        if os.path.exists(path):
            try:
                metrics = read_metrics(path)
            except (OSError, ValueError) as e:
                warn(f"{name}: metrics.csv unreadable ({e}); its curves are skipped")
        # Success by options needed comes from final.json when it has the search order; runs
        # written before that field existed may carry a re-evaluation of their policy.bin.
        # Likewise successes by options tried (per episode).
        needed = final.get("success_by_needed") if "search_order" in final else None
        tried = final.get("successes_by_tried")
        try:
            with open(os.path.join(folder, "reeval", "final.json")) as f:
                reeval = json.load(f)
            needed = needed or reeval["success_by_needed"]
            tried = tried or reeval.get("successes_by_tried")
        except (OSError, ValueError, KeyError):
            pass
        wall = final.get("train_wall_time_s")
        if method in HEAD_STARTS:
            if metrics is not None:
                metrics = with_head_start(folder, metrics, name, warn)
            wall = add_stage_time(folder, method, wall)
        runs.append({"name": name, "task": task, "method": method, "seed": seed,
                     "final": final, "metrics": metrics, "needed": needed, "tried": tried,
                     "robust": read_robust(folder, name, warn), "train_wall_s": wall})
    return runs


HEAD_STARTS = {"critiq+retry": "critiq"}  # method: the subfolder of the stage that starts it
CURVE_KEYS = ("wall_time_s", "env_steps", "eval/val_success", "eval/val_exploration_level")


def add_stage_time(folder, method, wall):
    """A head-started run's train wall time with its first stage's added (None when either is
    missing), so that its cost counts the whole method."""
    try:
        with open(os.path.join(folder, HEAD_STARTS[method], "final.json")) as f:
            return float(wall) + float(json.load(f)["train_wall_time_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def with_head_start(folder, metrics, name, warn):
    """A head-started run's curves from its start: the first stage's rows (CritiQ's iterations),
    then the run's own with the first stage's wall time and env steps (its student's and the
    teacher's) added, so that time and steps to a level count the whole method."""
    stage = os.path.join(folder, HEAD_STARTS[name.split("__")[1]])
    try:
        first = read_metrics(os.path.join(stage, "metrics.csv"))
        with open(os.path.join(stage, "final.json")) as f:
            final = json.load(f)
        wall, steps = float(final["train_wall_time_s"]), float(final["train_env_steps"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        warn(f"{name}: its first stage is unreadable ({type(e).__name__}); its curves start at the second")
        return metrics
    out = dict(metrics)
    out["wall_time_s"] = metrics["wall_time_s"] + wall
    out["env_steps"] = metrics["env_steps"] + steps
    for k in CURVE_KEYS:
        if k in first:
            out[k] = np.concatenate([first[k], out[k]])
    n = len(out["wall_time_s"])
    return {k: v for k, v in out.items() if len(v) == n}  # the rest belong to one stage only


def ordered(methods):
    return sorted(methods, key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else 99, m))


def first_reach(metrics, level=0.95):
    """'560k steps, 29 min': the first evaluation with validation success >= level, else 'never'
    ('-' without the columns)."""
    if metrics is None or not {"eval/val_success", "env_steps", "wall_time_s"} <= metrics.keys():
        return "-"
    hits = np.nonzero(metrics["eval/val_success"] >= level - 1e-9)[0]
    if len(hits) == 0:
        return "never"
    i = hits[0]
    return f"{metrics['env_steps'][i] / 1000:.0f}k steps, {metrics['wall_time_s'][i] / 60:.0f} min"


def table(runs):
    tasks = sorted({r["task"] for r in runs})
    methods = ordered({r["method"] for r in runs})
    lines = ["| task | method | seeds | success (mean ± 95% CI) | per seed | exploration level | "
             "teacher queries | train wall time (min, stages included) | last iterate, validation success | "
             "successes that tried every option (per seed) | validation >= 0.95 first at |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    summary = {}
    for t in tasks:
        for m in methods:
            rs = [r for r in runs if r["task"] == t and r["method"] == m]
            if not rs:
                continue
            succ = [r["final"]["success_rate"] for r in rs]
            mean, half = ci95(succ)
            summary[(t, m)] = (mean, half)
            expl = [r["final"].get("exploration_level", 0) for r in rs]
            queries = [r["final"].get("teacher_queries") for r in rs]
            q = "-" if any(x is None for x in queries) else f"{np.mean(queries):.0f}"
            wall = [r["train_wall_s"] for r in rs]
            w = "-" if any(x is None for x in wall) else f"{np.mean(wall) / 60:.1f}"
            per = ", ".join(f"{s:.2f}" for s in succ)
            # The returned policy is the best iterate on validation; the last one shows drift.
            last = [r["metrics"]["eval/val_success"][-1] for r in rs
                    if r["metrics"] is not None and "eval/val_success" in r["metrics"]]
            lv = f"{np.mean(last):.2f}" if len(last) == len(rs) else "-"
            # Successes found at the last option tried, of the episodes: those needed every one.
            alls = ", ".join(f"{r['tried'][-1]}/{r['final'].get('episodes', '?')}"
                             if r["tried"] else "-" for r in rs)
            reach = "; ".join(first_reach(r["metrics"]) for r in rs)
            lines.append(f"| {t} | {m} | {len(rs)} | {show(mean, half)} | {per} | "
                         f"{min(expl)}-{max(expl)} | {q} | {w} | {lv} | {alls} | {reach} |")
    return "\n".join(lines) + "\n", summary


def figures(runs, summary, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r["task"] for r in runs})
    methods = ordered({r["method"] for r in runs})
    written = []

    # Success per task and method with the 95% interval over seeds.
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(len(methods), 1)
    for j, m in enumerate(methods):
        xs, ys, es = [], [], []
        for i, t in enumerate(tasks):
            if (t, m) in summary:
                xs.append(i + j * width)
                ys.append(summary[(t, m)][0])
                es.append(summary[(t, m)][1] or 0.0)
        ax.bar(xs, ys, width, yerr=es, capsize=3, label=m)
    ax.set_xticks([i + width * (len(methods) - 1) / 2 for i in range(len(tasks))])
    ax.set_xticklabels(tasks)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (100 test episodes)")
    ax.legend(ncol=len(methods), fontsize=8)
    ax.set_title("Success per task and method (95% interval over seeds)")
    fig.tight_layout()
    written.append(save(fig, out, "success.png"))

    def curve_fig(name, xkey, ykey, xlabel, ylabel, xscale=1.0, only=None, top=None):
        # `top`: that method is drawn last, dashed, over the others (whose curves it may share).
        order = sorted(enumerate(methods), key=lambda km: km[1] == top)
        fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
        for ax, t in zip(axes[0], tasks):
            for k, m in order:
                if only and m not in only:
                    continue
                style = {"linestyle": "--", "linewidth": 2.0, "zorder": 3} if m == top else {}
                for n, r in enumerate(x for x in runs if x["task"] == t and x["method"] == m):
                    d = r["metrics"]
                    if d is None or xkey not in d or ykey not in d:
                        continue
                    ax.plot(d[xkey] * xscale, d[ykey], color=f"C{k}", alpha=0.8,
                            label=m if n == 0 else None, marker=".", **style)
            ax.set_title(t)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
        fig.tight_layout()
        return save(fig, out, name)

    written.append(curve_fig("exploration_over_time.png", "wall_time_s",
                             "eval/val_exploration_level", "training time (min)",
                             "exploration level (options tried)", 1 / 60))
    written.append(curve_fig("learning_curves_time.png", "wall_time_s", "eval/val_success",
                             "training time (min)", "validation success", 1 / 60))
    written.append(curve_fig("learning_curves_steps.png", "env_steps", "eval/val_success",
                             "env steps", "validation success"))
    if "critiq+retry" in methods:  # the head start against its two parts, CritiQ's time included
        written.append(curve_fig("head_start_curves_time.png", "wall_time_s", "eval/val_success",
                                 "training time (min)", "validation success", 1 / 60,
                                 only={"critiq", "retry", "critiq+retry"}, top="critiq"))
    written.append(curve_fig("teacher_queries.png", "iteration", "teacher_queries", "iteration",
                             "teacher queries (cumulative)", only={"dagger", "critiq"}))
    written.append(curve_fig("dataset_size.png", "iteration", "dataset_size", "iteration",
                             "dataset size", only={"dagger", "critiq"}))
    written.append(curve_fig("aliasing_error.png", "iteration", "loss/imitation", "iteration",
                             "imitation loss floor (MSE)", only={"bc", "dagger", "critiq"}))

    # Success grouped by how many options the episode needed (the paper's real-robot figure).
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, t in zip(axes[0], tasks):
        for k, m in enumerate(methods):
            rs = [r for r in runs if r["task"] == t and r["method"] == m and r["needed"]]
            if not rs:
                continue
            eps = np.sum([r["needed"]["episodes"] for r in rs], axis=0)
            suc = np.sum([r["needed"]["successes"] for r in rs], axis=0)
            n = np.arange(1, len(eps))
            # Success among the episodes whose goal is the n-th option in the policy's own
            # search order (failures included), over all seeds.
            rate = suc[1:] / np.maximum(eps[1:], 1)
            ax.bar(n + (k - len(methods) / 2) * 0.15, rate, 0.15, color=f"C{k}", label=m)
            ax.set_xticks(n)
        ax.set_title(t)
        ax.set_xlabel("options needed (goal's rank in the search)")
        ax.set_ylabel("success")
        ax.set_ylim(0, 1.05)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    written.append(save(fig, out, "success_by_needed.png"))
    return written


def save(fig, out, name):
    import matplotlib.pyplot as plt
    path = os.path.join(out, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep", help="folder of <task>__<method>__<seed> run folders")
    p.add_argument("--out", help="report folder (default: SWEEP/report)")
    args = p.parse_args(argv)
    out = args.out or os.path.join(args.sweep, "report")
    if not os.path.isdir(args.sweep):
        p.error(f"no such sweep folder '{args.sweep}'")
    os.makedirs(out, exist_ok=True)
    warnings = []

    def warn(msg):
        warnings.append(msg)
        sys.stderr.write(f"report: {msg}\n")

    runs = load_runs(args.sweep, warn)
    if not runs:
        p.error(f"no usable run folders in '{args.sweep}'")
    md, summary = table(runs)
    robust = robustness_table(runs)
    if robust:
        md += "\n## Success under changed dynamics\n\n" + robust
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(md)
        for w in warnings:
            f.write(f"\n- skipped: {w}")
    written = figures(runs, summary, out)
    print(md)
    print("wrote " + ", ".join([os.path.join(out, "results.md")] + written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
