"""Figures and a markdown table from a sweep's run folders (reads only their CSV / JSON files).

    critiq-report runs/sweep --out runs/sweep/report

A run folder with a missing or malformed final.json, or a truncated metrics.csv, is reported by
name and skipped (its curves only, when just the CSV is bad). An experiment's report
(write_experiment_report, for experiment.py) adds a head (what made the runs, their training
time), the summary tables and the figures to that table, and uses only whole runs: given a check
(experiment.py passes runs.damage with the numpy reader of policy.bin), every run it does not use
is named with what is wrong, in the report and on stderr. Of the package, it imports runs.py only.
"""
import argparse
import json
import math
import os
import sys

import numpy as np

from critiq_retry.runs import (EVALUATION_ROWS, EVALUATION_SEED, FINAL, HEAD_START_STAGE, HYBRID, METHODS, METRICS,
                               base_method,
                               REEVAL, ROBUST, WriteError, copied, finished, logged_machines, metrics_columns,
                               parse_run_name, run_name, write_atomic, write_figure)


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
    return {h: np.asarray(v) for h, v in metrics_columns(path).items()}


def read_robust(folder, name, warn):
    """Success under each perturbation (robustness.py's RUN/robust/<label>/final.json)."""
    out = {}
    root = os.path.join(folder, ROBUST)
    if not os.path.isdir(root):
        return out
    for lab in sorted(os.listdir(root)):
        try:
            with open(os.path.join(root, lab, FINAL)) as f:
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
        note = ("; searcher = a learned teacher told the first option not yet tried, so it must go on from "
                "wrong ones (`evaluate --policy searcher --teacher RUN/policy.bin`)") if "searcher" in labels else ""
        lines += [f"**{t}** (success, mean over seeds; nominal = the test episodes unchanged{note})", "",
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


def not_used(name, problem):
    """The report's line for a run it does not use, damaged."""
    return f"{name}: damaged ({problem}); not used (critiq-sweep sets it aside and runs it again)"


def load_runs(sweep, warn, check=None):
    """The finished runs of `sweep` as the tables read them. check(folder): what is wrong with a
    finished run's folder, else None; a run it names is not used (warned with why)."""
    found = []
    for name in sorted(os.listdir(sweep)):
        folder = os.path.join(sweep, name)
        parts = parse_run_name(name)
        if not os.path.isdir(folder) or parts is None:
            continue
        task, method, seed = parts
        if not finished(folder):
            sys.stderr.write(f"report: {name}: not finished (no final.json); skipped\n")
            continue
        problem = check(folder) if check else None
        if problem:
            warn(not_used(name, problem))
            continue
        try:
            with open(os.path.join(folder, FINAL)) as f:
                final = json.load(f)
            float(final["success_rate"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            warn(f"{name}: no usable final.json ({type(e).__name__}: {e}); skipped")
            continue
        metrics = None
        path = os.path.join(folder, METRICS)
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
            with open(os.path.join(folder, REEVAL, FINAL)) as f:
                reeval = json.load(f)
            needed = needed or reeval["success_by_needed"]
            tried = tried or reeval.get("successes_by_tried")
        except (OSError, ValueError, KeyError):
            pass
        wall = final.get("train_wall_time_s")
        if base_method(method) in HYBRID:
            if metrics is not None:
                metrics = with_head_start(folder, metrics, name, warn)
            wall = add_stage_time(folder, wall)
        found.append({"name": name, "task": task, "method": method, "seed": seed,
                      "final": final, "metrics": metrics, "needed": needed, "tried": tried,
                      "robust": read_robust(folder, name, warn), "train_wall_s": wall})
    return found


CURVE_KEYS = ("wall_time_s", "env_steps", "eval/val_success", "eval/val_exploration_level")


def add_stage_time(folder, wall):
    """A head-started run's train wall time with its first stage's added (None when either is
    missing), so that its cost counts the whole method."""
    try:
        with open(os.path.join(folder, HEAD_START_STAGE, FINAL)) as f:
            return float(wall) + float(json.load(f)["train_wall_time_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def with_head_start(folder, metrics, name, warn):
    """A head-started run's curves from its start: the first stage's rows (CritiQ's iterations),
    then the run's own with the first stage's wall time and env steps (its student's and the
    teacher's) added, so that time and steps to a level count the whole method."""
    stage = os.path.join(folder, HEAD_START_STAGE)
    try:
        first = read_metrics(os.path.join(stage, METRICS))
        with open(os.path.join(stage, FINAL)) as f:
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
    """Rows in the tables' order: by method, each method before its variants (by name)."""
    def key(m):
        base = base_method(m)
        return (METHODS.index(base) if base else 99, m != base, m)
    return sorted(methods, key=key)


def on_task(e, row, task):
    """Whether the experiment runs `row` on `task` (a variant may name its own tasks)."""
    return task in e.get("rows", {}).get(row, {}).get("tasks", e["tasks"])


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
    write_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


# --- an experiment's report (experiment.py writes it) ---------------------------------------

def run_machines(root, check=None):
    """{machine line: finished run folders (training runs and the teacher and ceiling evaluations)
    whose log.txt names it}, and how many finished run folders name none (their log.txt predates
    the machine line, 2026-12-17). A run resumed on another machine counts under each; one that
    check(folder) names (damaged) does not count."""
    made, unknown = {}, 0
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        folder = os.path.join(root, name)
        if not finished(folder) or (check and check(folder)):
            continue
        lines = logged_machines(folder)
        for m in lines:
            made[m] = made.get(m, 0) + 1
        unknown += not lines
    return made, unknown


def train_hours(root, check=None):
    """(hours, runs): the train wall time summed over the finished training runs (a head start's
    first stage included unless it was copied from the critiq row, which counts it already), as
    each run's final.json records it; evaluations and the runs check(folder) names are not counted."""
    stages = ("", HEAD_START_STAGE)
    total, count = 0.0, 0
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        folder = os.path.join(root, name)
        seconds = []
        for sub in stages:
            if sub and copied(os.path.join(folder, sub)):
                continue
            try:
                with open(os.path.join(folder, sub, FINAL)) as f:
                    seconds.append(float(json.load(f)["train_wall_time_s"]))
            except (OSError, ValueError, KeyError, TypeError):
                pass
        if finished(folder) and seconds and not (check and check(folder)):
            total += sum(seconds)
            count += 1
    return total / 3600, count


def seed_results(e, root, task, row, check=None):
    """{seed: test success} of a row's finished, whole runs on one task."""
    out = {}
    for seed in e["seeds"]:
        folder = os.path.join(root, run_name(task, row, seed))
        try:
            with open(os.path.join(folder, FINAL)) as f:
                value = float(json.load(f)["success_rate"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if not (check and check(folder)):
            out[seed] = value
    return out


def effects_table(e, root, check=None):
    """Each variant with a baseline: per task, its test success minus the baseline's, seed by
    seed (the seeds both finished), as a mean with a 95% Student-t interval over those seeds
    ("" without such variants)."""
    rows = [r for r in ordered(e.get("rows", {})) if e["rows"][r].get("baseline") and r in e["methods"]]
    if not rows:
        return ""
    lines = ["| task | row | against | seeds | effect on success (mean ± 95% CI) | per seed |", "|---|---|---|---|---|---|"]
    for task in e["tasks"]:
        for r in rows:
            if not on_task(e, r, task):
                continue
            base = e["rows"][r]["baseline"]
            a, b = seed_results(e, root, task, r, check), seed_results(e, root, task, base, check)
            both = [s for s in e["seeds"] if s in a and s in b]
            if not both:
                lines.append(f"| {task} | {r} | {base} | 0 | not run yet | - |")
                continue
            d = [a[s] - b[s] for s in both]
            mean, half = ci95(d)
            effect = f"{mean:+.2f}" if half is None else f"{mean:+.2f} ± {half:.2f}"
            lines.append(f"| {task} | {r} | {base} | {len(both)} | {effect} | "
                         f"{', '.join(f'{x:+.2f}' for x in d)} |")
    return "\n".join(lines) + "\n"


def evaluation_rows(e, task):
    """The teacher's and the ceiling's rows of a task: at its option count, then at each of the
    experiment's other counts ([ceiling] options: teacher-nK, ceiling-nK)."""
    out = list(EVALUATION_ROWS)
    for k in e.get("ceiling", {}).get("options", {}).get(task, []):
        out += [f"teacher-n{k}", f"ceiling-n{k}"]
    return out


def is_evaluation(row):
    return row in EVALUATION_ROWS or row.split("-n")[0] in EVALUATION_ROWS


def row_results(e, root, task, method, check=None):
    """(seeds asked, test successes of those finished and whole: none that check(folder) names)
    for one table row."""
    seeds = [EVALUATION_SEED] if is_evaluation(method) else e["seeds"]
    vals = []
    for seed in seeds:
        folder = os.path.join(root, run_name(task, method, seed))
        try:
            with open(os.path.join(folder, FINAL)) as f:
                value = float(json.load(f)["success_rate"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if not (check and check(folder)):
            vals.append(value)
    return seeds, vals


def summary_table(e, root, check=None):
    """docs/results.md's summary: per task and method, finished seeds, mean ± 95% interval, per
    seed, the paper's number; then the teacher and ceiling rows."""
    lines = ["| task | method | seeds done | success (mean ± 95% CI) | per seed | paper |", "|---|---|---|---|---|---|"]
    for task in e["tasks"]:
        for method in ordered(set(e["methods"])) + evaluation_rows(e, task):
            if not is_evaluation(method) and not on_task(e, method, task):
                continue
            seeds, vals = row_results(e, root, task, method, check)
            paper = e["paper"].get(task, {}).get(method)
            paper = "-" if paper is None else f"{paper:.2f}"
            if not vals:
                lines.append(f"| {task} | {method} | 0/{len(seeds)} | not run yet | - | {paper} |")
                continue
            done = "-" if is_evaluation(method) else f"{len(vals)}/{len(seeds)}"
            per = ", ".join(f"{v:.2f}" for v in vals)
            lines.append(f"| {task} | {method} | {done} | {show(*ci95(vals))} | {per} | {paper} |")
    return "\n".join(lines) + "\n"


def compact_table(e, root, check=None):
    """README's table: a row per task, a column per method; each cell ours (seeds done) / paper."""
    methods = ordered(set(e["methods"]))
    lines = ["| task | " + " | ".join(methods) + " | ceiling | teacher |",
             "|---" * (len(methods) + 3) + "|"]
    for task in e["tasks"]:
        cells = []
        for method in methods + list(EVALUATION_ROWS):
            if method not in EVALUATION_ROWS and not on_task(e, method, task):
                cells.append("")
                continue
            seeds, vals = row_results(e, root, task, method, check)
            paper = e["paper"].get(task, {}).get(method)
            ours = "-" if not vals else show(*ci95(vals))
            if vals and len(seeds) > 1:
                ours += f" ({len(vals)}/{len(seeds)})"
            cells.append(ours if paper is None else f"{ours} / {paper:.2f}")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def train_time_line(e, root, check=None):
    hours, count = train_hours(root, check)
    jobs = max(int(e.get("jobs", 1)), 1)
    return (f"- Training time: {hours:.1f} hours summed over the {count} finished training runs (train wall "
            f"time in each final.json, each run beside others on the machines above; evaluations not "
            f"counted), so about {hours / jobs:.1f} hours at {jobs} runs at a time if they pack evenly.")


def variants_table(e):
    """The experiment's variant rows: each one's method, the flags it adds (after the method's
    own), its tasks and what it is for ("" without variants)."""
    rows = {r: v for r, v in e.get("rows", {}).items() if "method" in v and r in e["methods"]}
    if not rows:
        return ""
    lines = ["| row | method | flags added | tasks | what it is |", "|---|---|---|---|---|"]
    for r in ordered(rows):
        v = rows[r]
        # The flags every task gets, in one code span; a task's own and the CritiQ stage's after it.
        common = " ".join(filter(None, [v["flags"]] + ([f"--teacher {v['teacher']}'s run"] if v.get("teacher") else [])))
        parts = ([f"`{common}`"] if common else []) + [f"{t} also `{x}`" for t, x in v["task_flags"].items()] \
            + ([f"CritiQ stage `{v['critiq_flags']}`"] if v["critiq_flags"] else [])
        tasks = "all" if v["tasks"] == list(e["tasks"]) else ", ".join(v["tasks"])
        lines.append(f"| {r} | {v['method']} | {'; '.join(parts) or '(none)'} | {tasks} | {v['about']} |")
    return "\n".join(lines) + "\n"


def write_experiment_report(e, root, out_md, figures, made_on, settings, base, check=None):
    """An experiment's report into out_md: a head (the experiment file and its hash, this machine
    `made_on`, the machines that made the runs, the `settings` line on whether the runs hold what
    the file asks now, the training time), the summary, every row (main's table) and the figures
    (in `figures`); summary.md and summary_compact.md beside the run folders in `root`. `e` is
    the experiment file as experiment.load reads it; paths are shown from `base` (the repository).
    check(folder): what is wrong with a finished run's folder, else None; the tables and counts
    leave out the runs it names, and the report names each (load_runs)."""
    if check is not None:  # each folder checked once (a policy.bin loaded once)
        seen, judge = {}, check

        def check(folder):
            key = os.path.normpath(folder)
            if key not in seen:
                seen[key] = judge(folder)
            return seen[key]
    os.makedirs(figures, exist_ok=True)
    rc = main([root, "--out", figures], check)
    if rc != 0:
        return rc
    with open(os.path.join(figures, "results.md")) as f:
        body = f.read()
    os.remove(os.path.join(figures, "results.md"))
    made, unknown = run_machines(root, check)
    machines = "; ".join(f"{m} ({n} run{'s' * (n != 1)})" for m, n in sorted(made.items()))
    if unknown:
        machines += ("; " if machines else "") + f"not recorded ({unknown} runs made before log.txt named the machine)"
    rel = os.path.relpath(figures, os.path.dirname(out_md))
    pics = sorted(p for p in os.listdir(figures) if p.endswith(".png"))
    head = [f"# {e.get('description', e['name'])}", "",
            "Generated by `critiq-sweep " + os.path.relpath(e["path"], base) +
            "` from the run folders in `" + os.path.relpath(root, base) + "/`; do not edit by hand.", "",
            f"- Experiment file: `{os.path.relpath(e['path'], base)}`, sha256 `{e['hash']}...`",
            f"- Report made on: {made_on}",
            f"- Runs made on: {machines or 'no finished runs'}",
            settings,
            train_time_line(e, root, check),
            f"- Test seed {e['test_seed']} (100 test episodes per run unless the file says otherwise); "
            f"seeds {', '.join(map(str, e['seeds']))}; "
            "rows `teacher` (privileged) and `ceiling` (`evaluate --policy searcher:ORDER`, the teacher told only "
            "the tried flags: what a realizable student can reach) are evaluations, not training runs.",
            "- Intervals are 95% Student-t intervals over seeds; a single seed shows none. The same seed gives "
            "other numbers on another CPU (README, Reproducibility): compare statistics over seeds.", ""]
    variants = variants_table(e)
    if variants:
        head += ["## Variants", "", variants]
    summary = summary_table(e, root, check)
    effects = effects_table(e, root, check)
    if effects:
        summary += ("\n### Each variant against its baseline\n\nThe same seeds' test success, the variant's minus "
                    "the baseline's.\n\n" + effects)
    write_atomic(os.path.join(root, "summary.md"), summary)
    write_atomic(os.path.join(root, "summary_compact.md"), compact_table(e, root, check))
    write_atomic(out_md, "\n".join(head) + "\n## Summary\n\n" + summary + "\n## Every row\n\n" + body + "\n"
                 + "".join(f"\n![{p[:-4]}]({rel}/{p})\n" for p in pics))
    print(f"experiment: wrote {os.path.relpath(out_md, base)}")
    return 0


def main(argv=None, check=None):
    """critiq-report. check(folder): what is wrong with a finished run's folder, else None (see
    load_runs); the command itself reads only what it shows (final.json, metrics.csv)."""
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

    runs = load_runs(args.sweep, warn, check)
    if not runs:
        p.error(f"no usable run folders in '{args.sweep}'")
    md, summary = table(runs)
    robust = robustness_table(runs)
    if robust:
        md += "\n## Success under changed dynamics and starts\n\n" + robust
    try:
        write_atomic(os.path.join(out, "results.md"), md + "".join(f"\n- skipped: {w}" for w in warnings))
        written = figures(runs, summary, out)
    except WriteError as err:
        sys.stderr.write(f"error: {err}\n")
        return 1
    print(md)
    print("wrote " + ", ".join([os.path.join(out, "results.md")] + written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
