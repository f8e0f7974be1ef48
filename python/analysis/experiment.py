"""Runs an experiment file (experiments/*.toml) to its report: every training run, the teacher
and realizable-ceiling rows, the robustness evaluations, then the markdown and figures.

    critiq-sweep experiments/paper.toml [--jobs N] [--overwrite] [--build DIR]
                 [--runs-only] [--report-only] [--backend ray [--address ADDR]]

(critiq-experiment takes the same arguments.)

Run folders live in results/<name>/<task>__<method>__<seed>/. A folder is skipped only when its
config.json equals the config the binary would write for what the file asks now (the binary's
--print-config); a different one is refused, naming the settings that differ, unless
--overwrite (a config.json of an older version is compared as this build migrates it,
`--config FILE --print-config`); a run killed or stopped with a checkpoint resumes; anything
else (re)starts. Nothing runs before every folder has been checked. --backend ray runs the same
commands as Ray tasks (ray_backend.py), on folders every node sees. The report (the file's `report` path, docs/results.md
for the paper) carries the experiment file's hash and the machine (CPU, build flags).
"""
import argparse
import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

from critiq_retry import BUILD_HELP, ROOT, build_dir, sweep
from critiq_retry.procs import run_parallel

IMITATION = ("bc", "dagger", "critiq")
RL = ("sac", "retry")
# A head start: the run's CritiQ student (trained first, in the run folder's critiq/ subfolder,
# with the critiq method's flags) starts ReTRy's actor and feeds its BC term (retry_train
# --preset P --bc-dataset ...; the method's flags come after). The experiment's head_start names
# each task's preset (default head-start); whether that preset's actor starts from the student
# itself (--init-policy) or is fitted to its dataset:
HYBRID = ("critiq+retry",)
HEAD_STARTS = {"head-start": True, "head-start-64": False}
DEFAULT_HEAD_START = "head-start"
HEAD_START_STAGE = "critiq"
COPIED = "# copied from "  # the log.txt line of a head start's stage that copy_twin copied
THEN = "&&"  # joins the commands of a run with stages: each runs when the one before has finished
KEYS = {"name", "description", "tasks", "methods", "seeds", "test_seed", "threads", "jobs", "report",
        "figures", "flags", "task_flags", "head_start", "head_start_critiq_flags", "ceiling", "robustness",
        "paper"}
STOPPED = 75  # the trainers' exit status when a signal stopped them at a checkpoint
RUN_FILES = ("config.json", "metrics.csv", "final.json", "policy.bin", "checkpoint.bin", "progress.json",
             "log.txt")


class ExperimentError(Exception):
    pass


def load(path):
    """The experiment file, checked: unknown keys, methods or tasks are refused by name."""
    try:
        with open(path, "rb") as f:
            text = f.read()
        e = tomllib.loads(text.decode())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ExperimentError(f"{path}: {err}")
    unknown = set(e) - KEYS
    if unknown:
        raise ExperimentError(f"{path}: unknown keys {', '.join(sorted(unknown))} (expected {', '.join(sorted(KEYS))})")
    for key in ("name", "tasks", "methods", "seeds"):
        if key not in e:
            raise ExperimentError(f"{path}: '{key}' is required")
    for m in e["methods"]:
        if m not in IMITATION + RL + HYBRID:
            raise ExperimentError(f"{path}: unknown method '{m}' (expected {', '.join(IMITATION + RL + HYBRID)})")
    e.setdefault("test_seed", 12345)
    e.setdefault("threads", 1)
    e.setdefault("jobs", os.cpu_count() or 1)
    e.setdefault("flags", {})
    e.setdefault("task_flags", {})
    e.setdefault("head_start", {})
    # Flags for critiq+retry's CritiQ stage only: one string for every task, or a table by task.
    e.setdefault("head_start_critiq_flags", "")
    hs = e["head_start_critiq_flags"]
    if not (isinstance(hs, str) or (isinstance(hs, dict) and all(isinstance(v, str) for v in hs.values()))):
        raise ExperimentError(f"{path}: head_start_critiq_flags: expected a string of flags, or a table of "
                              "them by task")
    _check_names(path, e)
    for task, preset in e["head_start"].items():
        if preset not in HEAD_STARTS:
            raise ExperimentError(f"{path}: head_start.{task}: unknown preset '{preset}' (expected {', '.join(HEAD_STARTS)})")
    e.setdefault("ceiling", {})
    e.setdefault("robustness", {})
    e.setdefault("paper", {})
    e["hash"] = hashlib.sha256(text).hexdigest()[:16]
    e["path"] = path
    return e


def _check_names(path, e):
    """Refuses a table key that names no task of the experiment (or no method), which would
    otherwise give its flags to nothing without a word."""
    methods = IMITATION + RL + HYBRID
    def check(where, table, known, what):
        if not isinstance(table, dict):
            raise ExperimentError(f"{path}: {where}: expected a table")
        for k in table:
            if k not in known:
                raise ExperimentError(f"{path}: {where}.{k}: not {what} (expected {', '.join(known)})")
    for key in ("ceiling", "robustness", "paper"):
        if not isinstance(e.get(key, {}), dict):
            raise ExperimentError(f"{path}: {key}: expected a table")
    tasks = list(e["tasks"])
    check("flags", e["flags"], methods, "a method")
    check("task_flags", e["task_flags"], tasks, "one of the experiment's tasks")
    for task, table in e["task_flags"].items():
        check(f"task_flags.{task}", table, methods, "a method")
    check("head_start", e["head_start"], tasks, "one of the experiment's tasks")
    if isinstance(e["head_start_critiq_flags"], dict):
        check("head_start_critiq_flags", e["head_start_critiq_flags"], tasks, "one of the experiment's tasks")
    check("ceiling.order", e.get("ceiling", {}).get("order", {}), tasks, "one of the experiment's tasks")
    check("robustness.perturb", e.get("robustness", {}).get("perturb", {}), tasks, "one of the experiment's tasks")


def run_name(task, method, seed):
    return f"{task}__{method}__{seed}"


def train_command(build, e, task, method, seed, folder=""):
    """The trainer's command line for one run, without --out (the experiment's settings only). A
    critiq+retry run's is the ReTRy stage's, started from the CritiQ student in `folder`."""
    binary = "critiq_train" if method in IMITATION else "retry_train"
    flags = shlex.split(e["flags"].get(method, "")) + shlex.split(e["task_flags"].get(task, {}).get(method, ""))
    if method in HYBRID:
        stage = os.path.join(folder, HEAD_START_STAGE)
        preset = e["head_start"].get(task, DEFAULT_HEAD_START)
        start = ["--init-policy", os.path.join(stage, "policy.bin")] if HEAD_STARTS[preset] else []
        flags = ["--preset", preset] + start + ["--bc-dataset", os.path.join(stage, "dataset")] + flags
        method = "retry"
    return [os.path.join(build, binary), "--task", task, "--method", method, "--seed", str(seed),
            "--eval-seed", str(e["test_seed"])] + flags


def run_stages(build, e, task, method, seed, folder):
    """[(folder, command without --out)] of one run: its own, or a head start's CritiQ then ReTRy."""
    stages = []
    if method in HYBRID:
        hs = e["head_start_critiq_flags"]
        critiq = train_command(build, e, task, "critiq", seed) + shlex.split(hs.get(task, "") if isinstance(hs, dict) else hs)
        stages.append((os.path.join(folder, HEAD_START_STAGE), critiq))
    return stages + [(folder, train_command(build, e, task, method, seed, folder))]


def portable(config, name):
    """A config with the paths into its run folder (a head start's init_policy and bc_dataset)
    written from the folder's name on, so that a folder moved to another machine or checkout
    compares equal."""
    out = dict(config)
    for key in ("init_policy", "bc_dataset"):
        value = out.get(key)
        if isinstance(value, str) and f"/{name}/" in value:
            out[key] = name + "/" + value.split(f"/{name}/", 1)[1]
    return out


def stages_of(cmd):
    """The commands a run's command line joins with THEN."""
    out = [[]]
    for c in cmd:
        if c == THEN:
            out.append([])
        else:
            out[-1].append(c)
    return out


def stage_done(folder, last):
    """A stage has finished: final.json, and a stage that starts the next one keeps its dataset."""
    return os.path.exists(os.path.join(folder, "final.json")) and (last or os.path.isdir(os.path.join(folder, "dataset")))


def expected_config(cmd):
    """The config.json `cmd` would write (the binary's --print-config)."""
    r = subprocess.run(cmd + ["--print-config"], capture_output=True, text=True)
    if r.returncode != 0:
        raise ExperimentError(f"{' '.join(cmd[1:])}: {r.stderr.strip().removeprefix('error: ')}")
    return json.loads(r.stdout)


def config_difference(have, want, prefix=""):
    """'steps: 10 here, 600000 asked; ...' for the keys whose values differ."""
    out = []
    for k in sorted(set(have) | set(want)):
        a, b = have.get(k, "(missing)"), want.get(k, "(missing)")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_difference(a, b, prefix + k + ".")
        elif a != b:
            out.append(f"{prefix}{k}: {shown(a)} here, {shown(b)} asked")
    return out


def shown(value):
    """A config value as a message shows it: floats (float32 settings) to 7 significant digits."""
    return f"{value:.7g}" if isinstance(value, float) else json.dumps(value)


def plan_runs(e, build, root, overwrite):
    """(todo, skipped, refused): what to run, how many are done, and the folders that differ."""
    todo, skipped, refused = [], 0, []
    for method in e["methods"]:  # in the file's order: it says what runs first
        for task in e["tasks"]:
            for seed in e["seeds"]:
                name = run_name(task, method, seed)
                folder = os.path.join(root, name)
                stages = run_stages(build, e, task, method, seed, folder)
                diff, first_differing = [], None
                for i, (stage, cmd) in enumerate(stages):
                    want = expected_config(cmd)  # a bad flag is refused before anything runs
                    config = os.path.join(stage, "config.json")
                    if not os.path.exists(config):
                        continue
                    # The folder's config as this build reads it (older versions migrated).
                    try:
                        have = expected_config([cmd[0], "--config", config])
                        d = config_difference(portable(have, name), portable(want, name))
                    except ExperimentError as err:
                        d = [str(err)]
                    where = os.path.relpath(stage, folder)
                    diff += [x if where == "." else f"{where}/{x}" for x in d]
                    if d and first_differing is None:
                        first_differing = i
                if diff and not overwrite:
                    refused.append(f"{name}: {'; '.join(diff)}")
                    continue
                if not diff and os.path.exists(os.path.join(folder, "final.json")):
                    skipped += 1
                    continue
                if diff:  # --overwrite: from the first stage that differs on (those before it stay)
                    for stage, _ in stages[first_differing:]:
                        clear_run(stage)
                # Resumed from its checkpoint or (re)started, as launch_command decides when it runs.
                run = []
                for stage, cmd in stages:
                    run += ([THEN] if run else []) + cmd + ["--out", stage, "--quiet", "--threads", str(e["threads"])]
                todo.append((name, folder, run))
    return todo, skipped, refused


def clear_run(folder):
    """A run folder as before its run (its robustness evaluations go too)."""
    for f in RUN_FILES:
        if os.path.exists(os.path.join(folder, f)):
            os.remove(os.path.join(folder, f))
    shutil.rmtree(os.path.join(folder, "robust"), ignore_errors=True)


def is_training(cmd):
    return os.path.basename(cmd[0]) in ("retry_train", "critiq_train")


def launch_command(folder, cmd):
    """What to run for a training run's folder now (for a retried task too): None when it has
    finished, --resume when it has a checkpoint, else `cmd` in a cleared folder (a run killed, or
    whose node vanished, before its first checkpoint). A run with stages (THEN) runs its first
    unfinished stage; the stages after it are cleared, since they start from its results. A head
    start's CritiQ stage is copied from the critiq row instead when that has made it (copy_twin)."""
    stages = stages_of(cmd)
    for i, c in enumerate(stages):
        stage = command_folder(c, folder)
        if stage_done(stage, i == len(stages) - 1):
            continue
        for later in stages[i + 1:]:
            clear_run(command_folder(later, folder))
        os.makedirs(stage, exist_ok=True)
        if i < len(stages) - 1 and copy_twin(folder, stage, c):
            continue
        if os.path.exists(os.path.join(stage, "checkpoint.bin")):
            return [c[0], "--resume", stage, "--quiet", "--threads", c[c.index("--threads") + 1]]
        clear_run(stage)
        return c
    return None


def twin_of(folder, stage):
    """The experiment's own critiq row a critiq+retry run's CritiQ stage would repeat:
    ROOT/TASK__critiq__SEED for ROOT/TASK__critiq+retry__SEED/critiq (else None)."""
    parts = os.path.basename(os.path.normpath(folder)).split("__")
    if len(parts) != 3 or parts[1] not in HYBRID or os.path.relpath(stage, folder) != HEAD_START_STAGE:
        return None
    return os.path.join(os.path.dirname(os.path.normpath(folder)), run_name(parts[0], "critiq", parts[2]))


def copy_twin(folder, stage, cmd):
    """A head start's CritiQ stage copied from the critiq row of the same task and seed when that
    row has finished with the config this stage asks (same build, machine and seed: the run it
    would make, bit for bit); its evaluations stay behind. True when copied."""
    twin = twin_of(folder, stage)
    if twin is None or not stage_done(twin, False):
        return False
    try:  # --print-config ignores the stage's --out, --quiet and --threads (not settings)
        same = expected_config([cmd[0], "--config", os.path.join(twin, "config.json")]) == expected_config(cmd)
    except ExperimentError:
        return False
    if not same:
        return False
    clear_run(stage)
    shutil.rmtree(os.path.join(stage, "dataset"), ignore_errors=True)
    shutil.copytree(twin, stage, dirs_exist_ok=True, ignore=lambda d, names: [
        n for n in names if d == twin and n in ("robust", "reeval", ".lock")])
    with open(os.path.join(stage, "log.txt"), "a") as log:
        log.write(f"{COPIED}{os.path.relpath(twin, stage)}: the critiq row, the same config\n")
    return True


def more_stages(folder, cmd):
    """True when a run with stages has finished one and has another to run."""
    return len(stages_of(cmd)) > 1 and not os.path.exists(os.path.join(folder, "final.json"))


def evaluation_record(args, folder):
    """An evaluation's arguments as its command.json keeps them: a --policy file as a path from the
    evaluation's folder, so a clone of the results elsewhere still matches its records."""
    out = list(args)
    for i in range(len(out) - 1):
        if out[i] == "--policy" and os.path.isfile(out[i + 1]):
            out[i + 1] = os.path.relpath(out[i + 1], folder)
    return out


def evaluation_jobs(e, build, root):
    """The teacher's and the realizable ceiling's rows, and the robustness evaluations."""
    jobs = []
    episodes = int(e["ceiling"].get("episodes", 100))
    for task in e["tasks"]:
        orders = e["ceiling"].get("order", {})
        for row, policy in (("teacher", "teacher"),
                            ("ceiling", "searcher" + (":" + orders[task] if task in orders else ""))):
            folder = os.path.join(root, run_name(task, row, "test"))
            args = ["--task", task, "--policy", policy, "--episodes", str(episodes), "--seed", str(e["test_seed"])]
            jobs.append((f"{task} {row}", folder, args))
    rob = e["robustness"]
    for task in e["tasks"]:
        for spec in rob.get("perturb", {}).get(task, []):
            for method in rob.get("methods", e["methods"]):
                for seed in e["seeds"]:
                    run = os.path.join(root, run_name(task, method, seed))
                    if not os.path.exists(os.path.join(run, "final.json")):
                        continue
                    folder = os.path.join(run, "robust", spec.replace("=", "_").replace(",", "+"))
                    args = ["--policy", os.path.join(run, "policy.bin"), "--episodes",
                            str(rob.get("episodes", 50)), "--seed", str(e["test_seed"]), "--perturb", spec]
                    jobs.append((f"{run_name(task, method, seed)} {spec}", folder, args))
    todo = []
    for label, folder, args in jobs:
        final = os.path.join(folder, "final.json")
        record = os.path.join(folder, "command.json")
        if os.path.exists(final) and os.path.exists(record):
            with open(record) as f:
                if json.load(f) in (evaluation_record(args, folder), args):  # args: an older record
                    continue
        todo.append((label, folder, args))
    return [(label, folder, [os.path.join(build, "evaluate")] + args + ["--out", folder, "--overwrite", "--quiet"])
            for label, folder, args in todo]


def run_all(todo, jobs, what, backend="local", address=None):
    """Runs `todo` ((name, folder, command) items) to their end on the backend; returns the names
    that failed. Training runs start as launch_command says, so a rerun or retry resumes them."""
    started, done, failed = time.time(), [0], []

    def finish(item, returncode, tail):
        name, folder, cmd = item
        done[0] += 1
        if returncode != 0 or not os.path.exists(os.path.join(folder, "final.json")):
            if returncode == STOPPED:
                tail = "stopped by a signal with a checkpoint: rerun the same command to resume\n" + tail
            failed.append(name)
            sys.stderr.write(f"{what}: {name} failed:\n{tail}\n")
        elif not is_training(cmd):
            with open(os.path.join(folder, "command.json"), "w") as f:
                json.dump(evaluation_record(cmd[1:cmd.index("--out")], folder), f)
        sys.stderr.write(f"{what}: {done[0]}/{len(todo)} done, {len(failed)} failed, "
                         f"{(time.time() - started) / 60:.1f} min ({name})\n")

    def tick(running, changed):  # the same live bar as sweep.py, from the runs' live.bin files
        if what == "runs":
            sweep.draw(done[0], len(todo), [sweep.read_fraction(item[1]) for item in running], len(failed), started,
                       force=changed)

    if backend == "ray":
        from critiq_retry import ray_backend
        ray_backend.run(todo, address, finish, tick)
        return failed

    logs = {}

    def start(item):
        name, folder, cmd = item
        os.makedirs(folder, exist_ok=True)
        if is_training(cmd):
            cmd = launch_command(folder, cmd) or [sys.executable, "-c", ""]
        stage = command_folder(cmd, folder)
        logs[folder] = (open_log(stage, cmd), stage)
        return subprocess.Popen(cmd, stdout=logs[folder][0], stderr=subprocess.STDOUT)

    def finish_local(item, proc, error):
        folder, stage = item[1], item[1]
        if folder in logs:
            log, stage = logs.pop(folder)
            log.close()
        if error is None and proc.returncode == 0 and more_stages(folder, item[2]):
            return True  # its next stage: start the item again
        finish(item, proc.returncode if error is None else -1, log_tail(stage) if error is None else str(error))

    run_parallel(todo, jobs, start, finish_local, tick, poll_s=0.5)
    return failed


def command_folder(cmd, default):
    """The folder a trainer's command writes (--out or --resume), else `default`."""
    for flag in ("--out", "--resume"):
        if flag in cmd[:-1]:
            return cmd[cmd.index(flag) + 1]
    return default


MACHINE_PREFIX = "# machine: "


def machine_line(build):
    cpu, cores, flags = machine(build)
    return f"{cpu}, {cores} cores; build: `{flags}`"


def open_log(folder, cmd):
    """The run folder's log.txt, opened for appending, with the machine (what made the numbers:
    the same seed rounds differently on another CPU) and the command line written first."""
    log = open(os.path.join(folder, "log.txt"), "a")
    if is_training(cmd) or os.path.basename(cmd[0]) == "evaluate":  # not run_all's no-op placeholder
        log.write(MACHINE_PREFIX + machine_line(os.path.dirname(cmd[0])) + "\n")
    log.write("$ " + " ".join(shlex.quote(c) for c in cmd) + "\n")
    log.flush()
    return log


def log_tail(folder, lines=5):
    try:
        with open(os.path.join(folder, "log.txt"), errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError:
        return ""


def machine(build):
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:  # written by CMake at configure time
        with open(os.path.join(build, "build_flags.txt")) as f:
            flags = f.read().strip()
    except OSError:
        flags = "unknown (no build_flags.txt in the build folder)"
    return cpu, os.cpu_count(), flags


EVALUATION_ROWS = ("ceiling", "teacher")


def run_machines(root):
    """{machine line: finished run folders (training runs and the teacher and ceiling evaluations)
    whose log.txt names it}, and how many finished run folders name none (their log.txt predates
    the machine line, 2026-12-17). A run resumed on another machine counts under each."""
    made, unknown = {}, 0
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        folder = os.path.join(root, name)
        if not os.path.exists(os.path.join(folder, "final.json")):
            continue
        try:
            with open(os.path.join(folder, "log.txt"), errors="replace") as f:
                lines = {l[len(MACHINE_PREFIX):].strip() for l in f if l.startswith(MACHINE_PREFIX)}
        except OSError:
            lines = set()
        for m in lines:
            made[m] = made.get(m, 0) + 1
        unknown += not lines
    return made, unknown


def _copied(stage):
    """Whether a head start's stage folder is a copy of the critiq row (copy_twin's log line)."""
    try:
        with open(os.path.join(stage, "log.txt")) as f:
            return any(line.startswith(COPIED) for line in f)
    except OSError:
        return False


def train_hours(root):
    """(hours, runs): the train wall time summed over the finished training runs (a head start's
    first stage included unless it was copied from the critiq row, which counts it already), as
    each run's final.json records it; evaluations are not counted."""
    from critiq_retry import report
    stages = ("",) + tuple(sorted(set(report.HEAD_STARTS.values())))
    total, runs = 0.0, 0
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        folder = os.path.join(root, name)
        seconds = []
        for sub in stages:
            if sub and _copied(os.path.join(folder, sub)):
                continue
            try:
                with open(os.path.join(folder, sub, "final.json")) as f:
                    seconds.append(float(json.load(f)["train_wall_time_s"]))
            except (OSError, ValueError, KeyError, TypeError):
                pass
        if os.path.exists(os.path.join(folder, "final.json")) and seconds:
            total += sum(seconds)
            runs += 1
    return total / 3600, runs


def row_results(e, root, task, method):
    """(seeds asked, test successes of those finished) for one table row."""
    seeds = ["test"] if method in EVALUATION_ROWS else e["seeds"]
    vals = []
    for seed in seeds:
        try:
            with open(os.path.join(root, run_name(task, method, seed), "final.json")) as f:
                vals.append(float(json.load(f)["success_rate"]))
        except (OSError, ValueError, KeyError):
            pass
    return seeds, vals


def summary_table(e, root):
    """docs/results.md's summary: per task and method, finished seeds, mean ± 95% interval, per
    seed, the paper's number; then the teacher and ceiling rows."""
    from critiq_retry import report
    lines = ["| task | method | seeds done | success (mean ± 95% CI) | per seed | paper |", "|---|---|---|---|---|---|"]
    for task in e["tasks"]:
        for method in report.ordered(set(e["methods"])) + list(EVALUATION_ROWS):
            seeds, vals = row_results(e, root, task, method)
            paper = e["paper"].get(task, {}).get(method)
            paper = "-" if paper is None else f"{paper:.2f}"
            if not vals:
                lines.append(f"| {task} | {method} | 0/{len(seeds)} | not run yet | - | {paper} |")
                continue
            done = "-" if method in EVALUATION_ROWS else f"{len(vals)}/{len(seeds)}"
            per = ", ".join(f"{v:.2f}" for v in vals)
            lines.append(f"| {task} | {method} | {done} | {report.show(*report.ci95(vals))} | {per} | {paper} |")
    return "\n".join(lines) + "\n"


def compact_table(e, root):
    """README's table: a row per task, a column per method; each cell ours (seeds done) / paper."""
    from critiq_retry import report
    methods = report.ordered(set(e["methods"]))
    lines = ["| task | " + " | ".join(methods) + " | ceiling | teacher |",
             "|---" * (len(methods) + 3) + "|"]
    for task in e["tasks"]:
        cells = []
        for method in methods + list(EVALUATION_ROWS):
            seeds, vals = row_results(e, root, task, method)
            paper = e["paper"].get(task, {}).get(method)
            ours = "-" if not vals else report.show(*report.ci95(vals))
            if vals and len(seeds) > 1:
                ours += f" ({len(vals)}/{len(seeds)})"
            cells.append(ours if paper is None else f"{ours} / {paper:.2f}")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def train_time_line(e, root):
    hours, runs = train_hours(root)
    jobs = max(int(e.get("jobs", 1)), 1)
    return (f"- Training time: {hours:.1f} hours summed over the {runs} finished training runs (train wall "
            f"time in each final.json, each run beside others on the machines above; evaluations not "
            f"counted), so about {hours / jobs:.1f} hours at {jobs} runs at a time if they pack evenly.")


def write_report(e, build, root):
    from critiq_retry import report
    out_md = os.path.join(ROOT, e.get("report", os.path.join("results", e["name"], "report.md")))
    figures = os.path.join(ROOT, e.get("figures", os.path.join("results", e["name"], "figures")))
    os.makedirs(figures, exist_ok=True)
    rc = report.main([root, "--out", figures])
    if rc != 0:
        return rc
    with open(os.path.join(figures, "results.md")) as f:
        body = f.read()
    os.remove(os.path.join(figures, "results.md"))
    made, unknown = run_machines(root)
    machines = "; ".join(f"{m} ({n} run{'s' * (n != 1)})" for m, n in sorted(made.items()))
    if unknown:
        machines += ("; " if machines else "") + f"not recorded ({unknown} runs made before log.txt named the machine)"
    rel = os.path.relpath(figures, os.path.dirname(out_md))
    pics = sorted(p for p in os.listdir(figures) if p.endswith(".png"))
    try:  # runs made with other settings than the file asks now are in the tables as they are
        stale = plan_runs(e, build, root, False)[2]
        settings = (("- Runs whose settings differ from what the experiment file asks now (in the tables as "
                     "they are; `--overwrite` reruns them): " + "; ".join(stale)) if stale else
                    "- Every finished run holds the settings the experiment file asks now.")
    except (ExperimentError, OSError) as err:
        settings = f"- Settings not checked against the experiment file ({err})."
    head = [f"# {e.get('description', e['name'])}", "",
            "Generated by `critiq-sweep " + os.path.relpath(e["path"], ROOT) +
            "` from the run folders in `" + os.path.relpath(root, ROOT) + "/`; do not edit by hand.", "",
            f"- Experiment file: `{os.path.relpath(e['path'], ROOT)}`, sha256 `{e['hash']}...`",
            f"- Report made on: {machine_line(build)}",
            f"- Runs made on: {machines or 'no finished runs'}",
            settings,
            train_time_line(e, root),
            f"- Test seed {e['test_seed']} (100 test episodes per run unless the file says otherwise); "
            f"seeds {', '.join(map(str, e['seeds']))}; "
            "rows `teacher` (privileged) and `ceiling` (`evaluate --policy searcher:ORDER`, the teacher told only "
            "the tried flags: what a realizable student can reach) are evaluations, not training runs.",
            "- Intervals are 95% Student-t intervals over seeds; a single seed shows none. The same seed gives "
            "other numbers on another CPU (README, Reproducibility): compare statistics over seeds.", ""]
    summary = summary_table(e, root)
    with open(os.path.join(root, "summary.md"), "w") as f:
        f.write(summary)
    with open(os.path.join(root, "summary_compact.md"), "w") as f:
        f.write(compact_table(e, root))
    with open(out_md, "w") as f:
        f.write("\n".join(head) + "\n## Summary\n\n" + summary + "\n## Every row\n\n" + body + "\n")
        for p in pics:
            f.write(f"\n![{p[:-4]}]({rel}/{p})\n")
    print(f"experiment: wrote {os.path.relpath(out_md, ROOT)}")
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("experiment", help="experiment file (TOML)")
    p.add_argument("--jobs", type=int, help="processes at a time (default: the file's, else the core count)")
    p.add_argument("--overwrite", action="store_true", help="replace run folders whose config differs")
    p.add_argument("--build", default=build_dir(), help=BUILD_HELP)
    p.add_argument("--out", help="run folders' root (default: results/<name>)")
    p.add_argument("--runs-only", action="store_true", help="training runs only: no evaluations, no report")
    p.add_argument("--skip-runs", action="store_true",
                   help="no training: evaluations of what is finished, then the report (beside a running --runs-only)")
    p.add_argument("--report-only", action="store_true", help="the report from the folders as they are")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local processes (default), or Ray tasks (critiq_retry.ray_backend; pip extra 'ray')")
    p.add_argument("--address", help="with --backend ray: the cluster to join (e.g. auto, or HOST:6379; "
                                     "default: start a local one)")
    args = p.parse_args(argv)
    if args.address and args.backend != "ray":
        p.error("--address needs --backend ray")
    try:
        e = load(args.experiment)
        root = args.out or os.path.join(ROOT, "results", e["name"])
        jobs = args.jobs or int(e["jobs"])
        if jobs < 1:
            p.error("--jobs must be >= 1")
        os.makedirs(root, exist_ok=True)
        started = time.time()
        failed = []
        if not args.report_only and not args.skip_runs:
            todo, skipped, refused = plan_runs(e, args.build, root, args.overwrite)
            if refused:
                sys.stderr.write("experiment: refused, these run folders hold other settings than "
                                 f"{args.experiment} asks (rerun with --overwrite to replace them):\n")
                for r in refused:
                    sys.stderr.write(f"  {r}\n")
                return 2
            sys.stderr.write(f"experiment {e['name']}: {len(todo)} runs to do, {skipped} done\n")
            failed += run_all(todo, jobs, "runs", args.backend, args.address)
        if not args.report_only and not args.runs_only:
            failed += run_all(evaluation_jobs(e, args.build, root), jobs, "evaluations", args.backend, args.address)
        if not args.runs_only:
            write_report(e, args.build, root)
    except ExperimentError as err:
        sys.stderr.write(f"error: {err}\n")
        return 2
    except KeyboardInterrupt:  # the trainers got the SIGINT too: each wrote a checkpoint
        sys.stderr.write("\nexperiment: interrupted; rerun the same command to resume\n")
        return 130
    print(f"experiment {e['name']}: {len(failed)} failed, {(time.time() - started) / 60:.1f} min")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
