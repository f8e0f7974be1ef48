"""Runs an experiment file (experiments/*.toml) to its report: every training run, the teacher
and realizable-ceiling rows, the robustness evaluations, then the markdown and figures.

    critiq-sweep experiments/paper.toml [--jobs N] [--overwrite] [--build DIR]
                 [--runs-only] [--report-only] [--backend ray [--address ADDR]]

(critiq-experiment takes the same arguments.)

A row is a method or a variant of one ([variants]: a method plus flags under a name of its own,
METHOD-LABEL, or a grid of them, one row per point; expand_variants). A variant may learn from a
learned teacher: `teacher = "sac-teacher"` names a row of method sac trained on the teacher's view
(`--view teacher`), and each of its runs takes that row's run of the same task and seed
(`--teacher .../<task>__sac-teacher__<seed>/policy.bin`, for a head start's CritiQ stage too);
the teachers' runs go first, and a run whose teacher failed is not started. Run folders live in
results/<name>/<task>__<row>__<seed>/. A folder is skipped only when its
config.json equals the config the binary would write for what the file asks now (the binary's
--print-config); a different one is refused, naming the settings that differ, unless
--overwrite (a config.json of an older version is compared as this build migrates it,
`--config FILE --print-config`); a run killed or stopped with a checkpoint resumes; anything
else (re)starts. A finished folder that is not whole (runs.damage: each file read and checked,
policy.bin loaded) is named with what is wrong, moved to RESULTS/.damaged/<name>.<time>/ (never
deleted) and run again from the start, unless a live trainer holds it (its .lock), which is
left as it is; likewise an evaluation whose final.json is not whole. Nothing runs before every
folder has been checked. --backend ray runs the same commands as Ray tasks (ray_backend.py), on
folders every node sees. The report (the file's `report` path, docs/results.md
for the paper) carries the experiment file's hash and the machine (CPU, build flags).

This module is the planner: the experiment file, the runs and evaluations it asks for, which
folders are done, refused or to run, and the backend that runs them (local_backend.py,
ray_backend.py, both over runs.py, where runs, their commands and jobs are defined); report.py
writes the report.
"""
import argparse
import hashlib
import json
import os
import shlex
import sys
import time

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

from critiq_retry import BUILD_HELP, ROOT, build_dir, local_backend, progress, ray_backend, report, runs
from critiq_retry.policy import Policy
from critiq_retry.runs import HYBRID, METHODS, RunError, base_method, merge_flags, run_name

# The preset of a task's head start (critiq+retry) when the experiment's head_start names none;
# which presets are head starts, and whether each starts ReTRy's actor from the CritiQ student
# itself (--init-policy) or fits it to the student's dataset, retry_train says (runs.head_starts).
DEFAULT_HEAD_START = "head-start"
KEYS = {"name", "description", "tasks", "methods", "seeds", "test_seed", "threads", "jobs", "report",
        "figures", "flags", "task_flags", "head_start", "head_start_critiq_flags", "ceiling", "robustness",
        "paper", "variants"}
VARIANT_KEYS = {"method", "flags", "task_flags", "head_start_critiq_flags", "grid", "tasks", "about", "baseline",
                "teacher"}


class ExperimentError(RunError):
    """An experiment file the runner refuses (a RunError: what a binary refuses is caught alike)."""


def load(path, build=None, check_presets=True):
    """The experiment file, checked: unknown keys, methods or tasks are refused by name, and a
    head_start preset that is not one of the build's head starts (check_presets; read from
    build/retry_train, default the build folder in use)."""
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
    e["rows"] = expand_variants(path, e)
    for name, v in e["rows"].items():  # a baseline is a row the file runs
        if v.get("baseline") and v["baseline"] not in e["methods"] and v["baseline"] not in e["rows"]:
            raise ExperimentError(f"{path}: variants.{v['variant']}: baseline '{v['baseline']}' is not a row of "
                                  "the experiment")
    for name, v in e["rows"].items():  # a learned teacher is a sac row the file runs on the variant's tasks
        t = v.get("teacher")
        if not t:
            continue
        where = f"{path}: variants.{v['variant']}: teacher '{t}'"
        if t not in e["methods"] and t not in e["rows"]:
            raise ExperimentError(f"{where} is not a row of the experiment")
        if base_method(t) != "sac" or e["rows"].get(t, {}).get("teacher"):
            raise ExperimentError(f"{where}: a teacher is a row of method sac (with --view teacher), "
                                  "itself without a teacher")
        missing = [x for x in v["tasks"] if x not in row_tasks(e, t)]
        if missing:
            raise ExperimentError(f"{where} does not run on {', '.join(missing)}")
    for m in e["methods"]:
        if m not in METHODS and m not in e.get("variants", {}):
            raise ExperimentError(f"{path}: unknown method '{m}' (expected {', '.join(METHODS)}, or a variant "
                                  "the file's [variants] defines)")
    # A grid variant stands for its rows, in their order.
    e["methods"] = [r for m in e["methods"] for r in (e["rows"].get(m, {}).get("points") or [m])]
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
    if check_presets and e["head_start"]:
        starts = runs.head_starts(build or build_dir())
        for task, preset in e["head_start"].items():
            if preset not in starts:
                raise ExperimentError(f"{path}: head_start.{task}: unknown preset '{preset}' (expected {', '.join(starts)})")
    e.setdefault("ceiling", {})
    e.setdefault("robustness", {})
    if "methods" in e["robustness"]:
        e["robustness"]["methods"] = [r for m in e["robustness"]["methods"]
                                      for r in (e["rows"].get(m, {}).get("points") or [m])]
    e.setdefault("paper", {})
    e["hash"] = hashlib.sha256(text).hexdigest()[:16]
    e["path"] = path
    return e


def expand_variants(path, e):
    """The file's [variants], checked and expanded: {row: {"method", "flags", "task_flags",
    "critiq_flags", "tasks", "about"}} for each row a variant gives (one, or one per point of its
    grid), and {variant: {"points": [rows]}} for a grid variant. A variant's name is its method's,
    a dash and a label (critiq-paper); a grid's rows add -KEYVALUE per key (retry-nstep-n1), its
    flags take {KEY} for the point's value."""
    rows = {}
    variants = e.get("variants", {})
    if not isinstance(variants, dict):
        raise ExperimentError(f"{path}: variants: expected a table")
    for name, v in variants.items():
        where = f"{path}: variants.{name}"
        if not isinstance(v, dict):
            raise ExperimentError(f"{where}: expected a table")
        unknown = set(v) - VARIANT_KEYS
        if unknown:
            raise ExperimentError(f"{where}: unknown keys {', '.join(sorted(unknown))} "
                                  f"(expected {', '.join(sorted(VARIANT_KEYS))})")
        method = v.get("method")
        if method not in METHODS:
            raise ExperimentError(f"{where}: method: expected one of {', '.join(METHODS)}, got {method!r}")
        if base_method(name) != method or name == method:
            raise ExperimentError(f"{where}: a variant's name is its method's, a dash and a label "
                                  f"({method}-LABEL, letters, digits, '.', '_', '=' or '-')")
        for key in ("flags", "head_start_critiq_flags", "about", "baseline", "teacher"):
            if not isinstance(v.get(key, ""), str):
                raise ExperimentError(f"{where}: {key}: expected a string")
        if v.get("head_start_critiq_flags") and method not in HYBRID:
            raise ExperimentError(f"{where}: head_start_critiq_flags: only a head start ({', '.join(HYBRID)}) "
                                  "has a CritiQ stage")
        task_flags = v.get("task_flags", {})
        if not isinstance(task_flags, dict) or not all(isinstance(x, str) for x in task_flags.values()):
            raise ExperimentError(f"{where}: task_flags: expected a table of flag strings by task")
        tasks = v.get("tasks", list(e["tasks"]))
        for t in list(task_flags) + list(tasks):
            if t not in e["tasks"]:
                raise ExperimentError(f"{where}: task '{t}' is not one of the experiment's tasks "
                                      f"({', '.join(e['tasks'])})")
        grid = v.get("grid", {})
        if not isinstance(grid, dict) or not all(isinstance(x, list) and x for x in grid.values()):
            raise ExperimentError(f"{where}: grid: expected a table of non-empty value lists")
        points = [{}]
        for key, values in grid.items():
            points = [dict(p, **{key: value}) for p in points for value in values]
        names = []
        for point in points:
            row = name + "".join(f"-{k}{x}" for k, x in point.items())
            if base_method(row) != method or row in rows:
                raise ExperimentError(f"{where}: grid point {point} gives the row name '{row}' "
                                      "(values must be letters, digits, '.', '_' or '-', and rows distinct)")

            def fill(text, point=point):
                try:
                    return text.format(**point)
                except (KeyError, IndexError, ValueError) as err:
                    raise ExperimentError(f"{where}: '{text}': cannot fill in {point} ({err!r}; a grid key is "
                                          "{KEY}, a literal brace {{ or }})")
            used = {k for k in grid if "{" + k + "}" in v.get("flags", "") + v.get("head_start_critiq_flags", "")
                    + "".join(task_flags.values())}
            if grid and used != set(grid):
                raise ExperimentError(f"{where}: grid key(s) {', '.join(sorted(set(grid) - used))} appear in no flags")
            rows[row] = {"method": method, "flags": fill(v.get("flags", "")), "tasks": list(tasks),
                         "task_flags": {t: fill(x) for t, x in task_flags.items()},
                         "critiq_flags": fill(v.get("head_start_critiq_flags", "")), "about": v.get("about", ""),
                         "baseline": v.get("baseline", ""), "teacher": v.get("teacher", ""), "variant": name,
                         "point": point}
            names.append(row)
        if grid:
            rows[name] = {"points": names}
    return rows


def row_tasks(e, row):
    """The tasks a row runs on: a variant's own list, else all the experiment's."""
    return e.get("rows", {}).get(row, {}).get("tasks", e["tasks"])


def _check_names(path, e):
    """Refuses a table key that names no task of the experiment (or no method), which would
    otherwise give its flags to nothing without a word."""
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
    check("flags", e["flags"], METHODS, "a method")
    check("task_flags", e["task_flags"], tasks, "one of the experiment's tasks")
    for task, table in e["task_flags"].items():
        check(f"task_flags.{task}", table, METHODS, "a method")
    check("head_start", e["head_start"], tasks, "one of the experiment's tasks")
    if isinstance(e["head_start_critiq_flags"], dict):
        check("head_start_critiq_flags", e["head_start_critiq_flags"], tasks, "one of the experiment's tasks")
    check("ceiling.order", e.get("ceiling", {}).get("order", {}), tasks, "one of the experiment's tasks")
    counts = e.get("ceiling", {}).get("options", {})
    check("ceiling.options", counts, tasks, "one of the experiment's tasks")
    for task, ks in counts.items():
        if not (isinstance(ks, list) and all(isinstance(k, int) and not isinstance(k, bool) and k >= 2 for k in ks)):
            raise ExperimentError(f"{path}: ceiling.options.{task}: expected a list of option counts (integers >= 2)")
    check("robustness.perturb", e.get("robustness", {}).get("perturb", {}), tasks, "one of the experiment's tasks")


def train_command(build, e, task, row, seed, folder=""):
    """The trainer's command line for one run, without --out (the experiment's settings only): the
    method's flags, its task's, then a variant's own (each replacing what it gives again). A
    critiq+retry run's is the ReTRy stage's, started from the CritiQ student in `folder`, under
    the task's head-start preset."""
    method = base_method(row) or row
    v = e.get("rows", {}).get(row, {})
    flags = merge_flags(shlex.split(e["flags"].get(method, "")),
                        shlex.split(e["task_flags"].get(task, {}).get(method, "")),
                        shlex.split(v.get("flags", "")), shlex.split(v.get("task_flags", {}).get(task, "")))
    preset = e["head_start"].get(task, DEFAULT_HEAD_START) if method in HYBRID else None
    return runs.train_command(build, task, method, seed, e["test_seed"], flags, preset, folder)


def teacher_of(e, row):
    """The row whose runs are `row`'s learned teacher (a variant's `teacher`), else None."""
    return e.get("rows", {}).get(row, {}).get("teacher") or None


def teacher_folder(e, task, row, seed, folder):
    """The run folder of `row`'s learned teacher for this task and seed, beside `folder`."""
    return os.path.join(os.path.dirname(folder), run_name(task, teacher_of(e, row), seed))


def run_stages(build, e, task, row, seed, folder):
    """[(folder, command without --out)] of one run: its own, or a head start's CritiQ then ReTRy
    (the CritiQ stage: the critiq method's flags, then head_start_critiq_flags, then a variant's),
    each with --teacher when the row learns from a learned teacher."""
    stages = []
    learned = (["--teacher", os.path.join(teacher_folder(e, task, row, seed, folder), runs.POLICY)]
               if teacher_of(e, row) else [])
    if (base_method(row) or row) in HYBRID:
        hs = e["head_start_critiq_flags"]
        critiq = merge_flags(train_command(build, e, task, "critiq", seed),
                             shlex.split(hs.get(task, "") if isinstance(hs, dict) else hs),
                             shlex.split(e.get("rows", {}).get(row, {}).get("critiq_flags", "")), learned)
        stages.append((os.path.join(folder, runs.HEAD_START_STAGE), critiq))
    return stages + [(folder, merge_flags(train_command(build, e, task, row, seed, folder), learned))]


def portable(config, name):
    """A config with the paths into its run folder (a head start's init_policy and bc_dataset)
    written from the folder's name on, and a learned teacher's policy.bin in a run folder beside
    it as ../<that folder>/policy.bin, so that a folder moved to another machine or checkout
    compares equal."""
    out = dict(config)
    for key in ("init_policy", "bc_dataset"):
        value = out.get(key)
        if isinstance(value, str) and f"/{name}/" in value:
            out[key] = name + "/" + value.split(f"/{name}/", 1)[1]
    value = out.get("teacher")
    if isinstance(value, str) and runs.parse_run_name(os.path.basename(os.path.dirname(value))):
        out["teacher"] = os.path.join("..", os.path.basename(os.path.dirname(value)), os.path.basename(value))
    return out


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


def damage(folder):
    """What is wrong with a finished run's or evaluation row's folder (runs.damage, policy.bin
    loaded with the numpy reader), else None."""
    return runs.damage(folder, Policy)


def file_hash(path):
    """The sha256 of a file's bytes, as hex."""
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def record_teacher(e, name, folder):
    """Writes, in a finished run of a row with a learned teacher, the hash of the teacher's
    policy.bin it learnt from (teachers' runs go first, so it is the one the run read)."""
    task, row, seed = runs.parse_run_name(name)
    if teacher_of(e, row) and runs.finished(folder):
        teacher = os.path.join(teacher_folder(e, task, row, seed, folder), runs.POLICY)
        runs.write_atomic(os.path.join(folder, runs.TEACHER_RECORD), file_hash(teacher) + "\n")


def teacher_changed(e, name, folder, redone):
    """Why a finished run of a row with a learned teacher no longer holds what the file asks,
    else None: its teacher's run is to be redone (a name in `redone`), or its policy.bin is not
    the one the run's record says it learnt from. A run without a record is not checked."""
    task, row, seed = runs.parse_run_name(name)
    if not teacher_of(e, row):
        return None
    teacher = teacher_folder(e, task, row, seed, folder)
    shown = os.path.join("..", os.path.basename(teacher), runs.POLICY)
    if os.path.basename(teacher) in redone:
        return f"teacher: its run {os.path.basename(teacher)} is to be redone"
    record = os.path.join(folder, runs.TEACHER_RECORD)
    if not os.path.exists(record):
        return None
    with open(record) as f:
        learnt = f.read().strip()
    policy = os.path.join(teacher, runs.POLICY)
    now = file_hash(policy) if os.path.exists(policy) else "none"
    return None if now == learnt else f"teacher: {shown} is not the policy.bin this run learnt from"


def shown_path(path):
    """A path as the runner's lines show it: from the current folder when it is under it."""
    rel = os.path.relpath(path)
    return path if rel == ".." or rel.startswith(".." + os.sep) else rel


def set_aside(root, damaged):
    """Moves each damaged (folder, what is wrong) to root/.damaged/ (runs.set_aside), one line
    each on stderr, and returns the folders left where they are because a live trainer holds them
    (never moved: it is still writing them)."""
    held = []
    for folder, problem in damaged:
        pid = runs.holder(folder)
        if pid is not None:
            held.append(folder)
            sys.stderr.write(f"{shown_path(folder)}: damaged ({problem}); a running trainer holds it (pid {pid}): "
                             "left as it is, not redone now\n")
            continue
        dest = runs.set_aside(root, folder)
        sys.stderr.write(f"{shown_path(folder)}: damaged ({problem}); moved to {shown_path(dest)}; redoing it\n")
    return held


def plan_runs(e, build, root, overwrite):
    """(todo, skipped, refused, damaged): what to run, how many are done, the folders that
    differ, and the (folder, what is wrong) of those that are finished but not whole (damage),
    which are in todo as fresh starts once set_aside has moved them. Moves nothing itself."""
    todo, skipped, refused, damaged, from_teachers = [], 0, [], [], []
    for method in e["methods"]:  # in the file's order: it says what runs first
        for task in row_tasks(e, method):
            for seed in e["seeds"]:
                name = run_name(task, method, seed)
                folder = os.path.join(root, name)
                stages = run_stages(build, e, task, method, seed, folder)
                wants = [runs.expected_config(cmd) for _, cmd in stages]  # a bad flag is refused before anything runs
                problem = damage(folder)
                if problem:  # a fresh start in its place, whatever its config held
                    damaged.append((folder, problem))
                    todo.append((name, folder, runs.staged_command(stages, e["threads"])))
                    continue
                diff, first_differing = [], None
                for i, ((stage, cmd), want) in enumerate(zip(stages, wants)):
                    config = os.path.join(stage, runs.CONFIG)
                    if not os.path.exists(config):
                        continue
                    # The folder's config as this build reads it (older versions migrated).
                    try:
                        have = runs.expected_config([cmd[0], "--config", config])
                        d = config_difference(portable(have, name), portable(want, name))
                    except RunError as err:
                        d = [str(err)]
                    where = os.path.relpath(stage, folder)
                    diff += [x if where == "." else f"{where}/{x}" for x in d]
                    if d and first_differing is None:
                        first_differing = i
                if diff and not overwrite:
                    refused.append(f"{name}: {'; '.join(diff)}")
                    continue
                if not diff and runs.finished(folder):
                    if teacher_of(e, method):  # checked once every run to redo is known
                        from_teachers.append((name, folder, stages))
                    else:
                        skipped += 1
                    continue
                if diff:  # --overwrite: from the first stage that differs on (those before it stay)
                    for stage, _ in stages[first_differing:]:
                        runs.clear_run(stage)
                # Resumed from its checkpoint or (re)started, as runs.launch_command decides when it runs.
                todo.append((name, folder, runs.staged_command(stages, e["threads"])))
    # Finished runs from a learned teacher whose teacher changed: redone from their first stage.
    redone = {item[0] for item in todo}
    for name, folder, stages in from_teachers:
        why = teacher_changed(e, name, folder, redone)
        if why is None:
            skipped += 1
        elif not overwrite:
            refused.append(f"{name}: {why}")
        else:
            for stage, _ in stages:
                runs.clear_run(stage)
            todo.append((name, folder, runs.staged_command(stages, e["threads"])))
    return todo, skipped, refused, damaged


def by_teacher(e, todo):
    """(the runs of rows that are other rows' learned teachers, the rest), both in todo's order:
    the teachers run first."""
    teachers = {teacher_of(e, row) for row in e["rows"]} - {None}
    first, then = [], []
    for item in todo:
        (first if runs.parse_run_name(item[0])[1] in teachers else then).append(item)
    return first, then


def ready(e, todo):
    """(the runs whose learned teacher, if any, has finished; [(name, teacher folder)] of those
    whose teacher has not)."""
    go, waiting, whole = [], [], {}
    for item in todo:
        task, row, seed = runs.parse_run_name(item[0])
        if teacher_of(e, row):
            teacher = teacher_folder(e, task, row, seed, item[1])
            if teacher not in whole:  # each teacher checked once, however many runs learn from it
                whole[teacher] = runs.finished(teacher) and not damage(teacher)
            if not whole[teacher]:
                waiting.append((item[0], teacher))
                continue
        go.append(item)
    return go, waiting


def plan_sweep(items, command, overwrite):
    """(todo, skipped, refused, damaged) for sweep.py's runs without an experiment file: items
    (task, method, seed, folder) in order. A finished folder is done only if it is whole and ran
    what is asked now (its config.json against command(item)'s --print-config); one that differs
    is refused by name unless `overwrite`; one that is not whole is in damaged, (folder, what is
    wrong), and in todo, for set_aside to move first; the others are to run."""
    todo, skipped, refused, damaged = [], 0, [], []
    for item in items:
        folder = item[-1]
        problem = damage(folder)
        if problem:
            damaged.append((folder, problem))
        elif runs.finished(folder):
            cmd = command(item)
            try:
                want = runs.expected_config(cmd)
                have = runs.expected_config([cmd[0], "--config", os.path.join(folder, runs.CONFIG)])
                diff = config_difference(have, want)
            except RunError as err:
                diff = [str(err)]
            if not diff:
                skipped += 1
                continue
            if not overwrite:
                refused.append(f"{os.path.basename(folder)}: {'; '.join(diff)}")
                continue
        todo.append(item)
    return todo, skipped, refused, damaged

def evaluation_record(args, folder):
    """An evaluation's arguments as its command.json keeps them: a --policy or --teacher file as a
    path from the evaluation's folder, so a clone of the results elsewhere still matches its records."""
    out = list(args)
    for i in range(len(out) - 1):
        if out[i] in ("--policy", "--teacher") and os.path.isfile(out[i + 1]):
            out[i + 1] = os.path.relpath(out[i + 1], folder)
    return out


# In [robustness] perturb: a learned teacher's run evaluated as the realizable searcher (told the
# first option not yet tried: `evaluate --task T --policy searcher --teacher RUN/policy.bin`), so
# that it must go on from wrong options as CritiQ's and ReTRy's teacher rollouts ask of it.
SEARCHER = "searcher"


def evaluation_jobs(e, build, root):
    """The teacher's and the realizable ceiling's rows, and the robustness evaluations (of whole
    runs). An evaluation whose final.json is not whole is set aside (set_aside) and done again."""
    jobs = []
    episodes = int(e["ceiling"].get("episodes", 100))
    for task in e["tasks"]:
        orders = e["ceiling"].get("order", {})
        rows = [("teacher", "teacher", []), ("ceiling", "searcher" + (":" + orders[task] if task in orders else ""), [])]
        for k in e["ceiling"].get("options", {}).get(task, []):  # other option counts: the natural search order
            rows += [(f"teacher-n{k}", "teacher", ["--options", str(k)]), (f"ceiling-n{k}", "searcher", ["--options", str(k)])]
        for row, policy, extra in rows:
            folder = os.path.join(root, run_name(task, row, runs.EVALUATION_SEED))
            args = ["--task", task, "--policy", policy, "--episodes", str(episodes), "--seed", str(e["test_seed"])] + extra
            jobs.append((f"{task} {row}", folder, args))
    rob = e["robustness"]
    for task in e["tasks"]:
        for spec in rob.get("perturb", {}).get(task, []):
            for method in rob.get("methods", e["methods"]):
                for seed in e["seeds"]:
                    run = os.path.join(root, run_name(task, method, seed))
                    if not runs.finished(run) or damage(run):
                        continue
                    folder = os.path.join(run, runs.ROBUST, runs.robust_label(spec))
                    common = ["--episodes", str(rob.get("episodes", 50)), "--seed", str(e["test_seed"])]
                    if spec == SEARCHER:  # a learned teacher as the realizable searcher, not a perturbation
                        args = ["--task", task, "--policy", "searcher", "--teacher", os.path.join(run, runs.POLICY)]
                        args += common
                    else:
                        args = ["--policy", os.path.join(run, runs.POLICY)] + common + ["--perturb", spec]
                    jobs.append((f"{run_name(task, method, seed)} {spec}", folder, args))
    todo, damaged = [], []
    for label, folder, args in jobs:
        record = os.path.join(folder, runs.RECORD)
        problem = runs.evaluation_damage(folder) if runs.finished(folder) else None
        if problem:
            damaged.append((folder, problem))
        elif runs.finished(folder) and os.path.exists(record):
            try:
                with open(record) as f:
                    if json.load(f) in (evaluation_record(args, folder), args):  # args: an older record
                        continue
            except (OSError, ValueError):  # an unreadable record: evaluated again
                pass
        todo.append((label, folder, args))
    set_aside(root, damaged)  # no trainer holds an evaluation's folder
    return [(label, folder, runs.evaluate_command(build, args, folder)) for label, folder, args in todo]


def run_all(todo, jobs, what, backend="local", address=None, after=None):
    """Runs `todo` ((name, folder, command) items) to their end on the backend; returns the names
    that failed. Training runs start as runs.launch_command says, so a rerun or retry resumes them.
    `after(name, folder)`, if given, is called for each training run that finished whole."""
    started, done, failed = time.time(), [0], []

    def finish(item, returncode, tail):
        name, folder, cmd = item
        done[0] += 1
        problem = None
        if returncode == 0 and runs.finished(folder):  # finished means whole
            problem = damage(folder) if runs.is_training(cmd) else runs.evaluation_damage(folder)
        if returncode != 0 or not runs.finished(folder) or problem:
            if returncode == runs.STOPPED:
                tail = "stopped by a signal with a checkpoint: rerun the same command to resume\n" + tail
            if problem:
                tail = f"finished, but damaged ({problem})\n" + tail
            failed.append(name)
            sys.stderr.write(f"{what}: {name} failed:\n{tail}\n")
        elif not runs.is_training(cmd):
            runs.write_atomic(os.path.join(folder, runs.RECORD),
                              json.dumps(evaluation_record(cmd[1:cmd.index("--out")], folder)))
        elif after is not None:
            after(name, folder)
        sys.stderr.write(f"{what}: {done[0]}/{len(todo)} done, {len(failed)} failed, "
                         f"{(time.time() - started) / 60:.1f} min ({name})\n")

    def tick(running, changed):  # the same live bar as sweep.py's, from the runs' live.bin files
        if what == "runs":
            progress.draw(done[0], len(todo), [progress.read_fraction(item[1]) for item in running], len(failed),
                          started, force=changed)

    if backend == "ray":
        ray_backend.run(todo, address, finish, tick)
    else:
        local_backend.run(todo, jobs, finish, tick)
    return failed


def write_report(e, build, root):
    """The experiment's report (report.write_experiment_report) at the file's `report` and
    `figures` paths, with the runs whose settings the file no longer asks named."""
    out_md = os.path.join(ROOT, e.get("report", os.path.join("results", e["name"], "report.md")))
    figures = os.path.join(ROOT, e.get("figures", os.path.join("results", e["name"], "figures")))
    try:  # runs made with other settings than the file asks now are in the tables as they are
        stale = plan_runs(e, build, root, False)[2]
        settings = (("- Runs whose settings differ from what the experiment file asks now (in the tables as "
                     "they are; `--overwrite` reruns them): " + "; ".join(stale)) if stale else
                    "- Every finished run holds the settings the experiment file asks now.")
    except (RunError, OSError) as err:
        settings = f"- Settings not checked against the experiment file ({err})."
    return report.write_experiment_report(e, root, out_md, figures, runs.machine_line(build), settings, ROOT, damage)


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
        # The report alone needs no binaries (a clone's results): its settings line says so then.
        e = load(args.experiment, args.build, check_presets=not args.report_only)
        root = args.out or os.path.join(ROOT, "results", e["name"])
        jobs = args.jobs or int(e["jobs"])
        if jobs < 1:
            p.error("--jobs must be >= 1")
        os.makedirs(root, exist_ok=True)
        started = time.time()
        failed = []
        if not args.report_only and not args.skip_runs:
            todo, skipped, refused, damaged = plan_runs(e, args.build, root, args.overwrite)
            if refused:
                sys.stderr.write("experiment: refused, these run folders hold other settings than "
                                 f"{args.experiment} asks (rerun with --overwrite to replace them):\n")
                for r in refused:
                    sys.stderr.write(f"  {r}\n")
                return 2
            held = set_aside(root, damaged)
            todo = [item for item in todo if item[1] not in held]
            sys.stderr.write(f"experiment {e['name']}: {len(todo)} runs to do, {skipped} done\n")
            first, then = by_teacher(e, todo)
            failed += run_all(first, jobs, "teachers' runs", args.backend, args.address) if first else []
            then, waiting = ready(e, then)
            for name, teacher in waiting:
                sys.stderr.write(f"runs: {name} not started: its teacher's run {shown_path(teacher)} has not finished\n")
            failed += [name for name, _ in waiting] + run_all(then, jobs, "runs", args.backend, args.address,
                                                              after=lambda name, folder: record_teacher(e, name, folder))
        if not args.report_only and not args.runs_only:
            failed += run_all(evaluation_jobs(e, args.build, root), jobs, "evaluations", args.backend, args.address)
        if not args.runs_only:
            write_report(e, args.build, root)
    except RunError as err:  # an ExperimentError, or what a binary refused
        sys.stderr.write(f"error: {err}\n")
        return 2
    except KeyboardInterrupt:  # the trainers got the SIGINT too: each wrote a checkpoint
        sys.stderr.write("\nexperiment: interrupted; rerun the same command to resume\n")
        return 130
    print(f"experiment {e['name']}: {len(failed)} failed, {(time.time() - started) / 60:.1f} min")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
