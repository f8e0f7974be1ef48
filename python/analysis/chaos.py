"""The experiment runner under random kills (scripts/chaos.sh): an experiment run undisturbed,
then again while trainers and the runner itself are killed at random moments, then compared.

    critiq-chaos [--experiment experiments/smoke.toml] [--kills 20] [--seed 0] [--backend local|ray]
                 [--out DIR]

The calm pass runs the experiment to its end into OUT/calm. The chaos pass runs it into OUT/chaos
and, at moments drawn from --seed over about the first 70% of the calm pass's time, sends SIGKILL
or SIGTERM
to a training or evaluation process of that pass, or to the runner itself (a quarter of the
kills; with --backend ray to a Ray worker instead, half of those), restarting the runner at once
whenever it is gone, as a user reruns a command. After the last kill the runner runs to its end,
and is started again until it exits 0 (a run whose trainer was still alive when the runner
restarted fails once on its lock). Then every run folder of both passes must hold the same
final.json and metrics.csv (clocks aside) and the same policy.bin bytes, and both reports the
same summary table. Prints each kill, the comparison, and exits 1 on any difference.
"""
import argparse
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time

from critiq_retry import BUILD_HELP, ROOT, build_dir, compare_runs, runs

KILLED = runs.TRAINERS + (runs.EVALUATE,)  # the processes a kill may hit, beside the runner


def experiment_copy(src, out, phase):
    """The experiment file with its report and figures under out/phase (both passes apart)."""
    text = open(src).read()
    text = re.sub(r'(?m)^report\s*=.*$', f'report = "{out}/{phase}/report.md"', text)
    text = re.sub(r'(?m)^figures\s*=.*$', f'figures = "{out}/{phase}/figures"', text)
    path = os.path.join(out, f"{phase}.toml")
    with open(path, "w") as f:
        f.write(text)
    return path


def runner_cmd(toml, root, build, backend):
    return [sys.executable, "-m", "critiq_retry.experiment", toml, "--out", root, "--build", build,
            "--backend", backend]


def trainers_of(root):
    return {pid: cmd for pid, cmd in runs.processes(root).items()
            if os.path.basename(cmd.split(" ")[0]) in KILLED}


def run_to_end(cmd, log, tries=5):
    """Runs the runner until it exits 0 (at most `tries` times); its last exit status."""
    status = None
    for _ in range(tries):
        status = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT)
        if status == 0:
            break
    return status


def main(argv=None):
    p = argparse.ArgumentParser(prog="critiq-chaos", description=__doc__.split("\n\n")[0])
    p.add_argument("--experiment", default=os.path.join(ROOT, "experiments", "smoke.toml"))
    p.add_argument("--kills", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="draws the kills' moments, targets and signals")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--out", default=None, help="work folder (default: a new one under /tmp)")
    p.add_argument("--keep-calm", action="store_true", help="reuse OUT/calm when it is finished")
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    args = p.parse_args(argv)
    out = os.path.abspath(args.out or f"/tmp/critiq-chaos-{os.getpid()}")
    os.makedirs(out, exist_ok=True)
    rng = random.Random(args.seed)
    calm, chaos = os.path.join(out, "calm", "runs"), os.path.join(out, "chaos", "runs")
    log = open(os.path.join(out, "runner.log"), "a")

    t0 = time.time()
    calm_s = None
    if not (args.keep_calm and os.path.exists(os.path.join(out, "calm", "report.md"))):
        shutil.rmtree(os.path.join(out, "calm"), ignore_errors=True)
        status = run_to_end(runner_cmd(experiment_copy(args.experiment, out, "calm"), calm, args.build, args.backend),
                            log, tries=1)
        if status != 0:
            sys.exit(f"error: the calm pass failed (exit {status}; see {out}/runner.log)")
        calm_s = time.time() - t0
        print(f"chaos: calm pass done in {calm_s / 60:.1f} min", flush=True)
    # The kills spread over about the first 70% of the calm pass's time (8 s apart at most).
    gap = min(8.0, max(0.5, 0.7 * (calm_s or 300.0) / max(args.kills, 1)))

    shutil.rmtree(os.path.join(out, "chaos"), ignore_errors=True)
    cmd = runner_cmd(experiment_copy(args.experiment, out, "chaos"), chaos, args.build, args.backend)
    def start():
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)

    runner = start()
    t1, kills, restarts = time.time(), 0, 0
    while kills < args.kills:
        time.sleep(rng.uniform(0.2, 2 * gap))
        if runner.poll() is not None:
            if runner.returncode == 0 and not trainers_of(chaos):
                print(f"chaos: the runner finished after {kills} kills; starting it again for the rest", flush=True)
            runner = start()
            restarts += 1
            continue
        sig = rng.choice([signal.SIGKILL, signal.SIGTERM])
        roll = rng.random()
        targets = sorted(trainers_of(chaos).items())
        if args.backend == "ray" and roll < 0.125:
            targets, what = sorted(runs.processes("ray::").items()), "Ray worker"
        elif roll < 0.25:
            targets, what = [(runner.pid, "the runner")], "runner"
        else:  # a trainer (none alive yet: the runner is starting, or between runs; wait)
            what = "trainer"
        if not targets:
            continue
        pid, name = targets[rng.randrange(len(targets))]
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            continue
        kills += 1
        shown = name if what == "runner" else " ".join(name.split(" ")[:1] + [w for w in name.split(" ") if chaos in w][:1])
        print(f"chaos: kill {kills}/{args.kills} at {time.time() - t1:.0f} s: {sig.name} to {what} {pid} "
              f"({shown.replace(chaos + '/', '')})", flush=True)
        if what == "runner":
            runner.wait()
            runner = start()
            restarts += 1
    runner.wait()
    while trainers_of(chaos):  # orphans of a killed runner finish their runs
        time.sleep(1)
    status = run_to_end(cmd, log)
    print(f"chaos: {kills} kills, {restarts} restarts; the chaos pass ended with exit {status} after "
          f"{(time.time() - t1) / 60:.1f} min", flush=True)

    diff = compare_runs.main([calm, chaos])
    same_summary = (open(os.path.join(calm, "summary.md")).read() == open(os.path.join(chaos, "summary.md")).read()
                    if os.path.exists(os.path.join(chaos, "summary.md")) else False)
    print(f"chaos: summary tables {'the same' if same_summary else 'DIFFER'}; run folders "
          f"{'the same' if diff == 0 else 'DIFFER'}")
    return 0 if status == 0 and diff == 0 and same_summary else 1


if __name__ == "__main__":
    sys.exit(main())
