"""Runs and their commands: the bottom of the package, which imports nothing of ours.

What a run is on disk and how one is run, for the backends (local_backend.py, ray_backend.py),
the planner (experiment.py, sweep.py) and the report (report.py) alike:

- the binaries, the method families and the head start's stage; the trainers' exit status when
  a signal stopped them (STOPPED);
- run folders (`<task>__<method>__<seed>`) and the files a run writes; what counts as finished,
  and whether a finished folder is whole (damage: each file read and checked, policy.bin loaded
  by a reader the caller passes in), whether a live trainer holds it (holder), and setting a
  damaged one aside (set_aside: RESULTS/.damaged/, never deleted);
- the preset facts, read from the binaries themselves (`retry_train --list-presets`);
- the commands to train and evaluate one run, and a run's stages (THEN);
- one job: a command list run with its output appended to its folder's log.txt (the machine and
  the command line first); what to run now for a run folder (finished: nothing; a checkpoint:
  --resume; else a fresh start), a head start's CritiQ stage copied from the critiq row.
"""
import csv
import fcntl
import io
import json
import math
import os
import platform
import re
import shlex
import shutil
import subprocess
import time

# The binaries, in the build folder.
CRITIQ_TRAIN = "critiq_train"
RETRY_TRAIN = "retry_train"
EVALUATE = "evaluate"
TRAINERS = (RETRY_TRAIN, CRITIQ_TRAIN)

# The method families: imitation (critiq_train), RL (retry_train), and the head start: the run's
# CritiQ student (trained first, in the run folder's critiq/ subfolder, with the critiq method's
# flags) starts ReTRy's actor and feeds its BC term (retry_train --preset P --bc-dataset ...).
IMITATION = ("bc", "dagger", "critiq")
RL = ("sac", "retry")
HYBRID = ("critiq+retry",)
METHODS = IMITATION + RL + HYBRID  # the tables' order too
HEAD_START_STAGE = "critiq"  # a hybrid run's subfolder for its CritiQ stage
# A row of an experiment is a method or a variant of one (experiment files' [variants]): a
# variant's name is its method's, a dash, and a label (critiq-paper, retry-nstep-n1), so that a
# run folder's name says which method it ran.
VARIANT_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=-]*$")

STOPPED = 75  # the trainers' exit status when a signal stopped them at a checkpoint
RESUME_FLAGS = ("--threads", "--checkpoint-every-s")  # what a trainer takes beside --resume

# Run folders: RESULTS/<task>__<method>__<seed>/; the teacher's and the realizable ceiling's rows
# are evaluations, in RESULTS/<task>__<row>__test/.
SEPARATOR = "__"
EVALUATION_ROWS = ("ceiling", "teacher")
EVALUATION_SEED = "test"
CONFIG = "config.json"
METRICS = "metrics.csv"
FINAL = "final.json"
POLICY = "policy.bin"
CHECKPOINT = "checkpoint.bin"
PROGRESS = "progress.json"
LOG = "log.txt"
DATASET = "dataset"  # critiq_train's (student observation, teacher action) pairs
LOCK = ".lock"  # held by a running trainer
ROBUST = "robust"  # RUN/robust/<label>/: the policy under changed dynamics
REEVAL = "reeval"  # RUN/reeval/: the policy evaluated again, unchanged
RECORD = "command.json"  # an evaluation's arguments, beside its final.json
TEACHER_RECORD = "teacher.sha256"  # a finished run from a learned teacher: its policy.bin's hash
RUN_FILES = (CONFIG, METRICS, FINAL, POLICY, CHECKPOINT, PROGRESS, LOG, TEACHER_RECORD)
DAMAGED = ".damaged"  # RESULTS/.damaged/<name>.<time>/: damaged run folders set aside, never deleted
# What a whole final.json has: an evaluation's (evaluate), and a training run's (the trainers add
# to the evaluate fields). Its dataset/ and live.bin are not asked of a finished run: results/ keeps
# neither in git.
EVALUATION_FIELDS = ("task", "policy", "episodes", "success_rate", "exploration_level")
TRAINING_FIELDS = EVALUATION_FIELDS + ("method", "seed", "train_env_steps", "train_wall_time_s")

# log.txt: the machine, then each command line ("$ ..."), then its output.
MACHINE_PREFIX = "# machine: "
COPIED = "# copied from "  # the log.txt line of a head start's stage that copy_twin copied
THEN = "&&"  # joins the commands of a run with stages: each runs when the one before has finished


class RunError(Exception):
    """A binary refused a command or a config, or is missing."""


class WriteError(RunError):
    """A file could not be written (a full disk, a read-only folder); what it held is kept."""


def write_atomic(path, data):
    """Writes `data` (str or bytes) to `path` whole or not at all: a temporary file beside it,
    flushed to disk, then renamed over it. On failure the temporary file goes, `path` keeps what
    it held, and WriteError says "cannot write 'PATH': REASON"."""
    tmp = f"{path}.tmp.{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise WriteError(f"cannot write '{path}': {err.strerror or err}") from None


def write_figure(fig, path, **savefig):
    """A matplotlib figure into `path` (PNG or as its extension says) with write_atomic."""
    buf = io.BytesIO()
    fig.savefig(buf, format=os.path.splitext(path)[1][1:] or "png", **savefig)
    write_atomic(path, buf.getvalue())


def run_name(task, method, seed):
    return f"{task}{SEPARATOR}{method}{SEPARATOR}{seed}"


def base_method(row):
    """The method a row runs: itself when it is one, else the longest method followed by a dash
    and a label (critiq-paper -> critiq, critiq+retry-4d -> critiq+retry); None otherwise."""
    if row in METHODS:
        return row
    for m in sorted(METHODS, key=len, reverse=True):
        if row.startswith(m + "-") and VARIANT_LABEL.match(row[len(m) + 1:]):
            return m
    return None


def merge_flags(*sources):
    """Flag lists joined, a later list's option replacing an earlier list's (its values with it;
    --no-X and --X are one option), since the trainers refuse an option given twice. Within one
    list nothing is merged."""
    def name(tok):
        return tok[5:] if tok.startswith("--no-") else tok[2:]

    def options(tokens):  # [(name or None, [tokens])]: an option and the values after it
        out = []
        for tok in tokens:
            if tok.startswith("--"):
                out.append((name(tok), [tok]))
            elif out:
                out[-1][1].append(tok)
            else:
                out.append((None, [tok]))
        return out

    merged = []
    for src in sources:
        given = options(list(src))
        later = {n for n, _ in given if n is not None}
        merged = [(n, toks) for n, toks in merged if n not in later] + given
    return [t for _, toks in merged for t in toks]


def parse_run_name(name):
    """(task, method, seed) of a run folder's name (seed a string), else None."""
    parts = name.split(SEPARATOR)
    return tuple(parts) if len(parts) == 3 else None


def robust_label(spec):
    """A folder name for a perturbation spec: drawer_friction=4 -> drawer_friction_4."""
    return spec.replace("=", "_").replace(",", "+")


def finished(folder):
    """A run (or evaluation) has finished when its final.json is there (whole or not: damage says)."""
    return os.path.exists(os.path.join(folder, FINAL))


# --- whether a finished folder is whole ----------------------------------------------------

def metrics_columns(path):
    """metrics.csv as {column: [floats]}; raises ValueError when empty, truncated or malformed."""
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
    return data


def _read_json(folder, name, problems):
    """The JSON object in folder/name, else None with what is wrong added to `problems`."""
    path = os.path.join(folder, name)
    if not os.path.exists(path):
        problems.append(f"{name} is missing")
        return None
    try:
        with open(path, encoding="utf-8") as f:
            value = json.load(f)
    except OSError as err:
        problems.append(f"{name} is unreadable ({err.strerror or err})")
        return None
    except ValueError:  # truncated, empty, not UTF-8
        problems.append(f"{name} is not JSON")
        return None
    if not isinstance(value, dict):
        problems.append(f"{name} is not a JSON object")
        return None
    return value


def _final_problems(folder, fields):
    problems = []
    final = _read_json(folder, FINAL, problems)
    if final is None:
        return problems
    lacking = [k for k in fields if k not in final]
    if lacking:
        problems.append(f"{FINAL} lacks {', '.join(lacking)}")
    rate = final.get("success_rate")
    if "success_rate" in final and not (isinstance(rate, (int, float)) and not isinstance(rate, bool)
                                        and math.isfinite(rate) and 0 <= rate <= 1):
        problems.append(f"{FINAL}: success_rate is not a rate in [0, 1] ({json.dumps(rate)})")
    episodes = final.get("episodes")
    if "episodes" in final and not (isinstance(episodes, int) and not isinstance(episodes, bool) and episodes > 0):
        problems.append(f"{FINAL}: episodes is not a positive count ({json.dumps(episodes)})")
    return problems


def _training_problems(folder, load_policy):
    problems = []
    _read_json(folder, CONFIG, problems)
    problems += _final_problems(folder, TRAINING_FIELDS)
    path = os.path.join(folder, METRICS)
    if not os.path.exists(path):
        problems.append(f"{METRICS} is missing")
    else:
        try:
            columns = metrics_columns(path)
            if not any(columns.values()):
                problems.append(f"{METRICS} has no rows")
        except (OSError, ValueError) as err:
            problems.append(f"{METRICS} is malformed ({err})")
    path = os.path.join(folder, POLICY)
    if not os.path.exists(path):
        problems.append(f"{POLICY} is missing")
    else:
        try:
            load_policy(path)
        except Exception as err:  # whatever the reader raises on a bad file, the run is not whole
            text = str(err).removeprefix(f"'{path}': ") or type(err).__name__
            problems.append(f"{POLICY} does not load ({text})")
    return problems


def evaluation_damage(folder):
    """What is wrong with an evaluation's folder (the teacher and ceiling rows, RUN/robust/<label>/)
    in words, else None: it needs only a whole final.json."""
    return "; ".join(_final_problems(folder, EVALUATION_FIELDS)) or None


def run_damage(folder, load_policy, stages=()):
    """What is wrong with a training run's folder in words ('final.json is not JSON', 'policy.bin is
    missing', 'critiq/metrics.csv has no rows', ...; several joined with '; '), else None. A run
    that has finished (its final.json is there) is whole when config.json parses, final.json has a
    finished run's fields, metrics.csv parses with a row at least and load_policy(policy.bin)
    returns (critiq_retry.policy.Policy; the caller passes it in, since this module imports
    nothing of ours). `stages`: the run's earlier stages (subfolders, a head start's critiq/), each
    checked alike when it or the run has finished. Nothing finished: None (not finished is not
    damage)."""
    problems = []
    done = finished(folder)
    if done:
        problems += _training_problems(folder, load_policy)
    for stage in stages:
        path = os.path.join(folder, stage)
        if done or finished(path):
            problems += [f"{stage}/{p}" for p in _training_problems(path, load_policy)]
    return "; ".join(problems) or None


def damage(folder, load_policy):
    """run_damage or evaluation_damage, as the folder's name says (<task>__<row>__test: an
    evaluation; <task>__critiq+retry__<seed>: a run with its critiq/ stage)."""
    parts = parse_run_name(os.path.basename(os.path.normpath(folder)))
    if parts is not None and (parts[1] in EVALUATION_ROWS or parts[2] == EVALUATION_SEED):
        return evaluation_damage(folder) if finished(folder) else None
    stages = (HEAD_START_STAGE,) if parts is not None and base_method(parts[1]) in HYBRID else ()
    return run_damage(folder, load_policy, stages)


def processes(pattern):
    """{pid: command line} of this machine's processes whose command line contains `pattern`."""
    out = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if pattern in cmd:
            out[int(pid)] = cmd
    return out


def last_json(cmd, env=None):
    """Runs cmd; returns the JSON object on its last line of stdout."""
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {p.returncode}):\n{p.stdout[-2000:]}")
    lines = [l for l in p.stdout.splitlines() if l.startswith("{")]
    if not lines:
        raise RuntimeError(f"{' '.join(cmd)} printed no JSON line:\n{p.stdout[-2000:]}")
    return json.loads(lines[-1])


def holder(folder):
    """The pid ('?' when it wrote none) of a live trainer holding the folder's .lock or its
    critiq/ stage's, else None. Tried with a shared lock, released at once: never waits."""
    for path in (os.path.join(folder, LOCK), os.path.join(folder, HEAD_START_STAGE, LOCK)):
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)
    return None


def set_aside(root, folder):
    """Moves `folder` (under `root`) to root/.damaged/<its path from root>.<time>/ and returns
    where: a damaged run kept as it was, for a look, while its run is done again."""
    rel = os.path.relpath(os.path.normpath(folder), root)
    base = os.path.join(root, DAMAGED, rel + "." + time.strftime("%Y%m%d-%H%M%S"))
    dest, n = base, 1
    while os.path.exists(dest):
        n += 1
        dest = f"{base}.{n}"
    os.makedirs(os.path.dirname(dest), exist_ok=True)
    os.rename(folder, dest)
    return dest


def trainer(method):
    """The binary that trains `method` (a head start's last stage: retry_train)."""
    return CRITIQ_TRAIN if method in IMITATION else RETRY_TRAIN


def is_training(cmd):
    return os.path.basename(cmd[0]) in TRAINERS


# --- preset facts, from the binaries -------------------------------------------------------

_presets = {}


def presets(build, binary=RETRY_TRAIN):
    """{name: {"doc": ..., "settings": {...}}}: `binary --list-presets`, each preset's settings
    that differ from the defaults as config.json writes them. Read once per process and build
    folder."""
    path = os.path.join(build, binary)
    key = os.path.realpath(path)
    if key not in _presets:
        if not os.path.isfile(path):
            raise RunError(f"{path}: no such binary (the presets come from its --list-presets; build it "
                           "with scripts/build.sh, or name the build folder with --build or $CRITIQ_BUILD)")
        r = subprocess.run([path, "--list-presets"], capture_output=True, text=True)
        if r.returncode != 0:
            raise RunError(f"{path} --list-presets: {r.stderr.strip().removeprefix('error: ')}")
        try:
            _presets[key] = json.loads(r.stdout)
        except ValueError as err:
            raise RunError(f"{path} --list-presets: not JSON ({err})")
    return _presets[key]


def head_starts(build):
    """{preset: whether it starts the actor from the CritiQ student (--init-policy)} for
    retry_train's head-start presets: those with a BC term on CritiQ's dataset (bc_weight > 0).
    One that fits its own actor to the dataset first (init_bc_steps > 0) takes no --init-policy."""
    out = {}
    for name, preset in presets(build, RETRY_TRAIN).items():
        settings = preset.get("settings", {})
        if settings.get("bc_weight", 0) > 0:
            out[name] = not settings.get("init_bc_steps", 0) > 0
    return out


# --- commands ------------------------------------------------------------------------------

def train_command(build, task, method, seed, eval_seed, flags=(), head_start=None, folder=""):
    """The trainer's command line for one run, without --out. A critiq+retry run's is the ReTRy
    stage's under the head-start preset `head_start`, started from the CritiQ student in
    folder/critiq (the flags come after the preset's)."""
    binary, flags = trainer(method), list(flags)
    if method in HYBRID:
        starts = head_starts(build)
        if head_start not in starts:
            raise RunError(f"unknown head-start preset '{head_start}' (expected {', '.join(starts)})")
        stage = os.path.join(folder, HEAD_START_STAGE)
        start = ["--init-policy", os.path.join(stage, POLICY)] if starts[head_start] else []
        flags = ["--preset", head_start] + start + ["--bc-dataset", os.path.join(stage, DATASET)] + flags
        method = "retry"
    return [os.path.join(build, binary), "--task", task, "--method", method, "--seed", str(seed),
            "--eval-seed", str(eval_seed)] + flags


def staged_command(stages, threads):
    """One command line for a run's [(folder, command without --out)] stages, joined with THEN."""
    run = []
    for stage, cmd in stages:
        run += ([THEN] if run else []) + cmd + ["--out", stage, "--quiet", "--threads", str(threads)]
    return run


def evaluate_command(build, args, folder):
    """`evaluate ARGS` into `folder`."""
    return [os.path.join(build, EVALUATE)] + list(args) + ["--out", folder, "--overwrite", "--quiet"]


def expected_config(cmd):
    """The config.json `cmd` would write (the binary's --print-config)."""
    r = subprocess.run(cmd + ["--print-config"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RunError(f"{' '.join(cmd[1:])}: {r.stderr.strip().removeprefix('error: ')}")
    return json.loads(r.stdout)


def stages_of(cmd):
    """The commands a run's command line joins with THEN."""
    out = [[]]
    for c in cmd:
        if c == THEN:
            out.append([])
        else:
            out[-1].append(c)
    return out


def command_folder(cmd, default):
    """The folder a trainer's command writes (--out or --resume), else `default`."""
    for flag in ("--out", "--resume"):
        if flag in cmd[:-1]:
            return cmd[cmd.index(flag) + 1]
    return default


# --- run folders ---------------------------------------------------------------------------

def stage_done(folder, last):
    """A stage has finished: final.json, and a stage that starts the next one keeps its dataset."""
    return finished(folder) and (last or os.path.isdir(os.path.join(folder, DATASET)))


def more_stages(folder, cmd):
    """True when a run with stages has finished one and has another to run."""
    return len(stages_of(cmd)) > 1 and not finished(folder)


def clear_run(folder):
    """A run folder as before its run (its robustness evaluations go too)."""
    for f in RUN_FILES:
        if os.path.exists(os.path.join(folder, f)):
            os.remove(os.path.join(folder, f))
    shutil.rmtree(os.path.join(folder, ROBUST), ignore_errors=True)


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
        if os.path.exists(os.path.join(stage, CHECKPOINT)):
            return [c[0], "--resume", stage, "--quiet", "--threads", c[c.index("--threads") + 1]]
        clear_run(stage)
        return c
    return None


def twins_of(folder, stage):
    """The experiment's own CritiQ rows a critiq+retry run's (or variant's) CritiQ stage may
    repeat: ROOT/TASK__critiq__SEED, then the critiq variants' ROOT/TASK__critiq-LABEL__SEED, for
    ROOT/TASK__<hybrid row>__SEED/critiq (else none)."""
    parts = parse_run_name(os.path.basename(os.path.normpath(folder)))
    if parts is None or base_method(parts[1]) not in HYBRID or os.path.relpath(stage, folder) != HEAD_START_STAGE:
        return []
    root = os.path.dirname(os.path.normpath(folder))
    try:
        names = sorted(os.listdir(root))
    except OSError:
        names = []
    variants = [n for n in names if (p := parse_run_name(n)) and p[0] == parts[0] and p[2] == parts[2]
                and p[1] != "critiq" and base_method(p[1]) == "critiq"]
    return [os.path.join(root, run_name(parts[0], "critiq", parts[2]))] + [os.path.join(root, n) for n in variants]


def copy_twin(folder, stage, cmd):
    """A head start's CritiQ stage copied from a CritiQ row (twins_of) of the same task and seed
    that has finished with the config this stage asks (same build, machine and seed: the run it
    would make, bit for bit); its evaluations stay behind. True when copied."""
    for twin in twins_of(folder, stage):
        if not stage_done(twin, False):
            continue
        try:  # --print-config ignores the stage's --out, --quiet and --threads (not settings)
            same = expected_config([cmd[0], "--config", os.path.join(twin, CONFIG)]) == expected_config(cmd)
        except RunError:
            continue
        if not same:
            continue
        clear_run(stage)
        shutil.rmtree(os.path.join(stage, DATASET), ignore_errors=True)
        shutil.copytree(twin, stage, dirs_exist_ok=True, ignore=lambda d, names, twin=twin: [
            n for n in names if d == twin and n in (ROBUST, REEVAL, LOCK)])
        with open(os.path.join(stage, LOG), "a") as log:
            log.write(f"{COPIED}{os.path.relpath(twin, stage)}: the {parse_run_name(os.path.basename(twin))[1]} "
                      "row, the same config\n")
        return True
    return False


def copied(stage):
    """Whether a head start's stage folder is a copy of the critiq row (copy_twin's log line)."""
    try:
        with open(os.path.join(stage, LOG)) as f:
            return any(line.startswith(COPIED) for line in f)
    except OSError:
        return False


# --- the machine and log.txt ---------------------------------------------------------------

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


def machine_line(build):
    cpu, cores, flags = machine(build)
    return f"{cpu}, {cores} cores; build: `{flags}`"


def open_log(folder, cmd):
    """The run folder's log.txt, opened for appending, with the machine (what made the numbers:
    the same seed rounds differently on another CPU) and the command line written first."""
    log = open(os.path.join(folder, LOG), "a")
    if is_training(cmd) or os.path.basename(cmd[0]) == EVALUATE:  # not the local backend's no-op placeholder
        log.write(MACHINE_PREFIX + machine_line(os.path.dirname(cmd[0])) + "\n")
    log.write("$ " + " ".join(shlex.quote(c) for c in cmd) + "\n")
    log.flush()
    return log


def log_tail(folder, lines=5, missing=""):
    """The last lines of the folder's log.txt (`missing` when it has none)."""
    try:
        with open(os.path.join(folder, LOG), errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError:
        return missing


def logged_machines(folder):
    """The machine lines of the folder's log.txt (a run resumed elsewhere names several)."""
    try:
        with open(os.path.join(folder, LOG), errors="replace") as f:
            return {l[len(MACHINE_PREFIX):].strip() for l in f if l.startswith(MACHINE_PREFIX)}
    except OSError:
        return set()


# --- one job -------------------------------------------------------------------------------

def begin_job(folder, cmd):
    """(command, folder it writes) of what one job runs now, or None when it is a training run
    that has finished. A training run starts as launch_command says (so a rerun or a retried
    task resumes it); an evaluation runs as it is. A training run's folder that a live trainer
    holds (another runner's, or one started by hand) raises OSError before anything in it is
    cleared or started."""
    os.makedirs(folder, exist_ok=True)
    if is_training(cmd):
        pid = holder(folder)
        if pid is not None:
            raise OSError(f"'{folder}' is in use by a running trainer (pid {pid}): not started, nothing in it changed")
    c = launch_command(folder, cmd) if is_training(cmd) else cmd
    return None if c is None else (c, command_folder(c, folder))


def start_job(cmd, folder, **popen):
    """Starts `cmd` with its output appended to folder/log.txt: (process, the open log, for the
    caller to close when it ends). Raises OSError, the log closed, when it cannot start."""
    log = open_log(folder, cmd)
    try:
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, **popen), log
    except OSError:
        log.close()
        raise


def run_job(cmd, folder, **popen):
    """Runs `cmd` to its end, its output appended to folder/log.txt: its exit status."""
    with open_log(folder, cmd) as log:
        return subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, **popen)
