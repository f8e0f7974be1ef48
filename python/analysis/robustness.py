"""Evaluates every trained policy of a sweep under changed dynamics (our stand-in for the paper's
real-robot test): `build/evaluate --policy RUN/policy.bin --perturb KEY=VALUE` per perturbation,
into RUN/robust/<label>/final.json, a few processes at a time.

    critiq-robustness runs/sweep [--jobs N] [--episodes 100] [--reeval] [--reeval-only]
    critiq-robustness --rounds RUN [RUN ...] [--jobs N] [--episodes 50]
                      [--plot FILE.png] [--after-val 0.95] [--from-round K]

The test episodes are the run's own (its final.json's eval_seed). With --reeval it also evaluates
each policy unchanged into RUN/reeval/final.json, for the fields a run's own final.json predates
(success by options tried, say). An evaluation whose final.json exists is skipped; a failed one is
reported with its error and does not stop the others. report.py turns the results into a table.

With --rounds the arguments are ReTRy run folders made with `retry_train --save-rounds`: every
RUN/rounds/round_NNN.bin is evaluated unchanged and under its task's perturbations, into
RUN/rounds_robust/round_NNN/<label>/final.json, and RUN/rounds_robust.csv gets a row per round
(its validation success from metrics.csv, then each evaluation's success): robustness across
training, beside what the run's pick of a round could see. It then summarises each run over its
late rounds, from the first whose validation success reaches --after-val (and is at least round
--from-round) to the last saved: each evaluation's mean and min, and the picked round's
(final.json's best_round), into RUN/rounds_summary.json and a table on stdout whose last line
averages the runs' means.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import time

from critiq_retry import BUILD_HELP, build_dir, runs
from critiq_retry.local_backend import run_parallel
from critiq_retry.runs import robust_label as label  # a perturbation spec's folder name

# Per task: changes the teacher mostly shrugs off (README, "Teacher under changed dynamics").
PERTURBATIONS = {
    "drawer": ["drawer_friction=4", "actuator_gain=0.5", "obs_noise=0.0025"],
    "push": ["block_mass=4", "block_friction=5", "obs_noise=0.005"],
    "nav": ["obs_noise=0.3"],
    "coin": ["obs_noise=0.05"],
}


def evaluation(build, policy, episodes, seed, out, spec):
    """The evaluate command of one policy into `out` (unchanged when spec is None), or None when
    out/final.json exists already."""
    if runs.finished(out):
        return None
    return [os.path.join(build, runs.EVALUATE), "--policy", policy, "--episodes", str(episodes),
            "--seed", str(seed), "--out", out, "--overwrite"] + ([] if spec is None else ["--perturb", spec])


def jobs_for(sweep, episodes, build, reeval=False, perturb=True):
    todo = []
    for name in sorted(os.listdir(sweep)):
        folder = os.path.join(sweep, name)
        parts = runs.parse_run_name(name)
        policy = os.path.join(folder, runs.POLICY)
        if parts is None or not os.path.isfile(policy):
            continue
        try:
            with open(os.path.join(folder, runs.FINAL)) as f:
                eval_seed = int(json.load(f).get("eval_seed", 12345))
        except (OSError, ValueError, TypeError):
            continue  # an unfinished run
        specs = ([None] if reeval else []) + (PERTURBATIONS.get(parts[0], []) if perturb else [])
        for spec in specs:
            sub = runs.REEVAL if spec is None else os.path.join(runs.ROBUST, label(spec))
            cmd = evaluation(build, policy, episodes, eval_seed, os.path.join(folder, sub), spec)
            if cmd:
                todo.append((f"{name} {spec or 'unchanged'}", cmd))
    return todo


def round_policies(run):
    """(round, path) of RUN/rounds/round_NNN.bin, in round order."""
    folder = os.path.join(run, "rounds")
    names = [n for n in os.listdir(folder) if n.startswith("round_") and n.endswith(".bin")]
    return sorted((int(n[len("round_"):-len(".bin")]), os.path.join(folder, n)) for n in names)


def run_task_and_seed(run):
    """The task and test seed of a run folder, from its config.json."""
    with open(os.path.join(run, runs.CONFIG)) as f:
        config = json.load(f)
    return config["task"], int(config.get("eval_seed", 12345))


def round_evaluation_dir(run, k, spec):
    """Where round k's evaluation under spec (None: unchanged) goes."""
    return os.path.join(run, "rounds_robust", f"round_{k:03d}", label(spec) if spec else "unchanged")


def round_jobs(run, episodes, build):
    task, eval_seed = run_task_and_seed(run)
    todo = []
    for k, policy in round_policies(run):
        for spec in [None] + PERTURBATIONS.get(task, []):
            cmd = evaluation(build, policy, episodes, eval_seed, round_evaluation_dir(run, k, spec), spec)
            if cmd:
                todo.append((f"{os.path.basename(run)} round {k} {spec or 'unchanged'}", cmd))
    return todo


def write_rounds_csv(run):
    """RUN/rounds_robust.csv: round, val_success, then the success of each evaluation done."""
    task, _ = run_task_and_seed(run)
    specs = [None] + PERTURBATIONS.get(task, [])
    with open(os.path.join(run, runs.METRICS)) as f:
        val = {int(r["round"]): r["eval/val_success"] for r in csv.DictReader(f)}
    lines = [",".join(["round", "val_success"] + [label(s) if s else "unchanged" for s in specs])]
    for k, _ in round_policies(run):
        cells = [str(k), val.get(k, "")]
        for spec in specs:
            path = os.path.join(round_evaluation_dir(run, k, spec), runs.FINAL)
            cells.append(f"{json.load(open(path))['success_rate']:.2f}" if os.path.exists(path) else "")
        lines.append(",".join(cells))
    runs.write_atomic(os.path.join(run, "rounds_robust.csv"), "\n".join(lines) + "\n")


def rounds_summary(run, after_val, from_round=1):
    """Robustness over a run's late rounds (rounds_robust.csv): from the first round (from
    from_round on) whose validation success reaches after_val to the last saved, each
    evaluation's mean and min success, and the picked round's. first_round is None when no round
    reaches after_val, and picked_round when the run has no final.json yet."""
    with open(os.path.join(run, "rounds_robust.csv")) as f:
        rows = list(csv.DictReader(f))
    cols = [c for c in (rows[0].keys() if rows else []) if c not in ("round", "val_success")]
    final = os.path.join(run, runs.FINAL)  # absent while a run is unfinished
    picked = None
    if os.path.exists(final):
        with open(final) as f:
            picked = int(json.load(f)["best_round"])
    late = [r for r in rows if r["val_success"] != "" and int(r["round"]) >= from_round]
    first = next((int(r["round"]) for r in late if float(r["val_success"]) >= after_val), None)
    late = [r for r in late if first is not None and int(r["round"]) >= first]
    summary = {"run": run, "after_val": after_val, "from_round": from_round, "first_round": first,
               "rounds": len(late), "picked_round": picked, "mean": {}, "min": {}, "picked": {}}
    for col in cols:
        xs = [float(r[col]) for r in late if r[col] != ""]
        if xs:
            summary["mean"][col] = sum(xs) / len(xs)
            summary["min"][col] = min(xs)
        at_pick = [float(r[col]) for r in rows if int(r["round"]) == picked and r[col] != ""]
        if at_pick:
            summary["picked"][col] = at_pick[0]
    runs.write_atomic(os.path.join(run, "rounds_summary.json"), json.dumps(summary, indent=1))
    return summary


def summary_table(summaries):
    """Markdown: a row per run (late rounds' mean (min) per evaluation, then the picked round's),
    and a last row averaging the means of the runs that reached the bar."""
    cols = []
    for s in summaries:
        cols += [c for c in s["mean"] if c not in cols]
    lines = ["| run | first round >= %.2f | late rounds | " % summaries[0]["after_val"]
             + " | ".join(f"{c}: mean (min) | picked" for c in cols) + " |",
             "|---" * (3 + 2 * len(cols)) + "|"]
    for s in summaries:
        cells = [os.path.basename(os.path.normpath(s["run"])),
                 "never" if s["first_round"] is None else str(s["first_round"]), str(s["rounds"])]
        for c in cols:
            cells.append(f"{s['mean'][c]:.2f} ({s['min'][c]:.2f})" if c in s["mean"] else "")
            cells.append(f"{s['picked'][c]:.2f} (round {s['picked_round']})" if c in s["picked"] else "")
        lines.append("| " + " | ".join(cells) + " |")
    reached = [s for s in summaries if s["first_round"] is not None]
    cells = [f"mean of {len(reached)} runs", "", ""]
    for c in cols:
        means = [s["mean"][c] for s in reached if c in s["mean"]]
        picks = [s["picked"][c] for s in summaries if c in s["picked"]]
        cells.append(f"{sum(means) / len(means):.2f}" if means else "")
        cells.append(f"{sum(picks) / len(picks):.2f}" if picks else "")
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_rounds(folders, path):
    """One panel per run: validation and each evaluation's success per round (rounds_robust.csv)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(folders), figsize=(4.2 * len(folders), 3.2), squeeze=False, sharey=True)
    for ax, run in zip(axes[0], folders):
        with open(os.path.join(run, "rounds_robust.csv")) as f:
            rows = list(csv.DictReader(f))
        rounds = [int(r["round"]) for r in rows]
        for col in rows[0].keys() if rows else []:
            if col == "round":
                continue
            xs = [k for k, r in zip(rounds, rows) if r[col] != ""]
            ys = [float(r[col]) for r in rows if r[col] != ""]
            ax.plot(xs, ys, marker=".", label="validation" if col == "val_success" else col,
                    linestyle="--" if col == "val_success" else "-")
        ax.set_title(os.path.basename(os.path.normpath(run)), fontsize=9)
        ax.set_xlabel("round")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("success")
    fig.tight_layout()
    runs.write_figure(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep", nargs="+",
                   help="folder of <task>__<method>__<seed> run folders (with --rounds: run folders)")
    p.add_argument("--rounds", action="store_true",
                   help="evaluate every round's actor of runs made with retry_train --save-rounds")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="evaluations at a time")
    p.add_argument("--episodes", type=int, default=100, help="test episodes per evaluation")
    p.add_argument("--plot", metavar="FILE.png",
                   help="with --rounds: draw each run's rounds_robust.csv (a panel per run)")
    p.add_argument("--after-val", type=float, default=0.95, metavar="V",
                   help="with --rounds: summarise the rounds from the first whose validation "
                        "success reaches V (default 0.95)")
    p.add_argument("--from-round", type=int, default=1, metavar="K",
                   help="with --rounds: and from round K on at the earliest (default 1)")
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    p.add_argument("--reeval", action="store_true",
                   help="also evaluate each policy unchanged, into RUN/reeval")
    p.add_argument("--reeval-only", action="store_true",
                   help="only the unchanged evaluation (--reeval without the perturbations)")
    args = p.parse_args(argv)
    if args.jobs < 1 or args.episodes < 1:
        p.error("--jobs and --episodes must be >= 1")
    if not 0 <= args.after_val <= 1:
        p.error("--after-val must be in [0, 1]")
    if args.from_round < 1:
        p.error("--from-round must be >= 1")
    if args.rounds:
        todo = []
        for run in args.sweep:
            if not os.path.isdir(os.path.join(run, "rounds")):
                p.error(f"'{run}' has no rounds/ folder (train it with retry_train --save-rounds)")
            todo += round_jobs(run, args.episodes, args.build)
    else:
        if len(args.sweep) != 1:
            p.error("one sweep folder (several run folders only with --rounds)")
        args.sweep = args.sweep[0]
        if not os.path.isdir(args.sweep):
            p.error(f"no such sweep folder '{args.sweep}'")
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
    if args.rounds:
        try:
            for run in args.sweep:
                write_rounds_csv(run)
            print(summary_table([rounds_summary(run, args.after_val, args.from_round) for run in args.sweep]))
            if args.plot:
                plot_rounds(args.sweep, args.plot)
        except runs.WriteError as err:
            sys.stderr.write(f"error: {err}\n")
            return 1
    print(f"robustness: {total - len(failed)}/{total} evaluations done, {len(failed)} failed, "
          f"{(time.time() - started) / 60:.1f} min")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
