"""Experiment files on a tiny real experiment: runs, evaluations and report; a rerun skips what
is done; a changed setting is refused naming it, with nothing overwritten; --overwrite replaces;
a damaged run is named, set aside and redone."""
import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess

import pytest
from conftest import BUILD, ROOT, SWEEP, needs_build

from critiq_retry import experiment, report, runs
from critiq_retry.compare_runs import timed

TINY = """
name = "tiny"
tasks = ["coin"]
methods = ["bc", "retry"]
seeds = [0, 1]
jobs = 2
report = "{report}"
figures = "{figures}"
[flags]
bc = "--demos 3 --bc-steps {bc_steps} --val-episodes 2 --eval-episodes 5"
retry = "--preset coin-small --eval-episodes 5"
[ceiling]
episodes = 10
order = {{ coin = "2,0,1" }}
[robustness]
episodes = 5
methods = ["bc"]
perturb = {{ coin = ["obs_noise=0.05"] }}
"""


def write(tmp_path, bc_steps=50):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(report=tmp_path / "report.md", figures=tmp_path / "figures", bc_steps=bc_steps))
    return path


def run(path, out, *args):
    cmd = [*SWEEP, str(path), "--out", str(out), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def digest(folder):
    h = hashlib.sha256()
    for root, _, files in sorted(os.walk(folder)):
        for f in sorted(files):
            if f == "log.txt":
                continue
            with open(os.path.join(root, f), "rb") as fh:
                h.update(f.encode() + fh.read())
    return h.hexdigest()


@needs_build
def test_experiment_runs_skips_refuses_and_overwrites(tmp_path):
    out = tmp_path / "runs"
    path = write(tmp_path)
    r = run(path, out)
    assert r.returncode == 0, r.stderr
    for name in ("coin__bc__0", "coin__bc__1", "coin__retry__0", "coin__retry__1"):
        final = json.load(open(out / name / "final.json"))
        assert final["eval_seed"] == 12345
    assert json.load(open(out / "coin__bc__0" / "config.json"))["bc_steps"] == 50
    ceiling = json.load(open(out / "coin__ceiling__test" / "final.json"))
    assert ceiling["policy"] == "searcher:2,0,1" and ceiling["success_rate"] >= 0.9
    assert (out / "coin__bc__0" / "robust" / "obs_noise_0.05" / "final.json").exists()
    report = (tmp_path / "report.md").read_text()
    assert "| coin | bc | 2 |" in report and "| coin | ceiling | 1 |" in report
    assert "sha256" in report and "Report made on:" in report
    # Each run's log.txt names the machine that made its numbers, and the report counts them.
    here = runs.machine_line(BUILD)
    assert (out / "coin__bc__0" / "log.txt").read_text().startswith(runs.MACHINE_PREFIX + here + "\n$ ")
    folders = [f for f in os.listdir(out) if (out / f / "final.json").exists()]
    assert f"- Runs made on: {here} ({len(folders)} runs)\n" in report
    assert "- Every finished run holds the settings the experiment file asks now.\n" in report

    # The same file again: every run and evaluation is skipped.
    before = digest(out)
    again = run(path, out)
    assert again.returncode == 0, again.stderr
    assert "0 runs to do, 4 done" in again.stderr
    assert digest(out) == before
    record = json.load(open(out / "coin__bc__0" / "robust" / "obs_noise_0.05" / "command.json"))
    assert record[record.index("--policy") + 1] == os.path.join("..", "..", "policy.bin")

    # A copy of the results at another path (a clone elsewhere): nothing to redo either.
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    elsewhere = run(path, moved)
    assert elsewhere.returncode == 0, elsewhere.stderr
    assert "0 runs to do, 4 done" in elsewhere.stderr and "evaluations:" not in elsewhere.stderr
    assert digest(moved) == before
    shutil.rmtree(moved)

    # A changed setting: refused, naming the run and the setting, nothing touched.
    changed = write(tmp_path, bc_steps=60)
    refused = run(changed, out)
    assert refused.returncode == 2
    assert "coin__bc__0: bc_steps: 50 here, 60 asked" in refused.stderr
    assert "coin__retry__0" not in refused.stderr  # unchanged runs are not named
    assert digest(out) == before

    # A config.json this build cannot read: refused by name, nothing touched.
    cfg = out / "coin__retry__1" / "config.json"
    good = cfg.read_bytes()
    cfg.write_text('{"task": 3}')
    broken = run(path, out)
    assert broken.returncode == 2
    assert "coin__retry__1:" in broken.stderr and "setting 'task': not a string" in broken.stderr
    cfg.write_bytes(good)
    assert digest(out) == before

    # --overwrite replaces exactly the changed runs.
    retry_final = (out / "coin__retry__0" / "final.json").read_bytes()
    done = run(changed, out, "--overwrite", "--runs-only")
    assert done.returncode == 0, done.stderr
    assert "2 runs to do, 2 done" in done.stderr
    assert json.load(open(out / "coin__bc__0" / "config.json"))["bc_steps"] == 60
    assert (out / "coin__retry__0" / "final.json").read_bytes() == retry_final

    # The report names the runs whose settings the file no longer asks for (the first file again).
    stale = run(write(tmp_path), out, "--report-only")
    assert stale.returncode == 0, stale.stderr
    report = (tmp_path / "report.md").read_text()
    assert "- Runs whose settings differ from what the experiment file asks now" in report
    assert "coin__bc__0: bc_steps: 60 here, 50 asked" in report and "coin__retry__0:" not in report


@needs_build
def test_damaged_runs_are_named_set_aside_and_redone(tmp_path):
    """Issue 46's case: one run's final.json truncated, another's policy.bin deleted (and the
    teacher row's final.json truncated). The report names each and leaves it out; the runner names
    each, moves it to RESULTS/.damaged/ (kept as it was) and runs it again from the start, never
    one a live trainer holds; then the table is whole again, with the same numbers."""
    out = tmp_path / "runs"
    path = write(tmp_path)
    assert run(path, out).returncode == 0
    bc, retry, teacher = out / "coin__bc__0", out / "coin__retry__1", out / "coin__teacher__test"
    untimed = lambda p: {k: v for k, v in json.load(open(p)).items() if not timed(k)}
    want = {d: (untimed(d / "final.json"), (d / "policy.bin").read_bytes()) for d in (bc, retry)}
    truncated = (bc / "final.json").read_bytes()[:40]
    (bc / "final.json").write_bytes(truncated)
    os.remove(retry / "policy.bin")
    (teacher / "final.json").write_bytes((teacher / "final.json").read_bytes()[:10])
    damaged = {bc: "final.json is not JSON", retry: "policy.bin is missing", teacher: "final.json is not JSON"}

    # The report alone: each damaged run named, in the report and on stderr, and not counted.
    alone = run(path, out, "--report-only")
    assert alone.returncode == 0, alone.stderr
    md = (tmp_path / "report.md").read_text()
    for folder, why in damaged.items():
        line = report.not_used(folder.name, why)
        assert f"- skipped: {line}\n" in md + "\n" and f"report: {line}\n" in alone.stderr, line
    assert "| coin | bc | 1/2 |" in md and "| coin | retry | 1/2 |" in md and "| coin | teacher | 0/1 |" in md
    assert "| coin | bc | 1 |" in md  # the row of every run, too

    # A folder a live trainer holds is never moved (held here as a trainer holds its .lock).
    moved = lambda folder: (rf"{re.escape(str(folder))}: damaged \({re.escape(damaged[folder])}\); moved to "
                            rf"({re.escape(str(out))}/\.damaged/{re.escape(folder.name)}\.\d{{8}}-\d{{6}}); redoing it\n")
    with open(retry / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("4242\n")
        lock.flush()
        held = run(path, out, "--runs-only")
    assert held.returncode == 0, held.stderr
    assert (f"{retry}: damaged (policy.bin is missing); a running trainer holds it (pid 4242): left as it is, "
            "not redone now\n") in held.stderr
    bc_aside = re.search(moved(bc), held.stderr).group(1)
    assert "1 runs to do, 2 done" in held.stderr
    assert not (retry / "policy.bin").exists() and (retry / "final.json").exists()

    # Released: the other run is set aside and redone, the teacher row evaluated again.
    r = run(path, out)
    assert r.returncode == 0, r.stderr
    retry_aside, teacher_aside = re.search(moved(retry), r.stderr).group(1), re.search(moved(teacher), r.stderr).group(1)
    assert "1 runs to do, 3 done" in r.stderr
    # The damaged folders are kept as they were; the runs in their place are fresh, with the same numbers.
    assert (tmp_path / "runs" / ".damaged" / bc_aside).exists()
    assert open(os.path.join(bc_aside, "final.json"), "rb").read() == truncated
    assert os.path.exists(os.path.join(retry_aside, "final.json")) and not os.path.exists(os.path.join(retry_aside, "policy.bin"))
    assert os.path.exists(os.path.join(bc_aside, "robust", "obs_noise_0.05", "final.json"))  # its evaluations went with it
    assert len(open(os.path.join(teacher_aside, "final.json"), "rb").read()) == 10
    for folder, (final, policy) in want.items():
        assert untimed(folder / "final.json") == final and (folder / "policy.bin").read_bytes() == policy, folder
        assert (folder / "log.txt").read_text().count("$ ") == 1, folder  # a fresh start, not a resume
    assert (bc / "robust" / "obs_noise_0.05" / "final.json").exists()  # its robustness evaluated again
    assert json.load(open(teacher / "final.json"))["success_rate"] == 1.0
    # The table is whole again: every seed counted, nothing named.
    md = (tmp_path / "report.md").read_text()
    assert "| coin | bc | 2/2 |" in md and "| coin | retry | 2/2 |" in md and "| coin | teacher | - |" in md
    assert "| coin | bc | 2 |" in md and "| coin | retry | 2 |" in md
    assert "damaged (" not in md and r.stderr.count("damaged (") == 2
    # And a rerun finds everything done (.damaged/ is not a run folder).
    again = run(path, out)
    assert again.returncode == 0 and "0 runs to do, 4 done" in again.stderr and "evaluations:" not in again.stderr


def test_bad_experiment_files_are_refused_by_name(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ntasks = ["coin"]\nmethods = ["bc", "ppo"]\nseeds = [0]\n')
    with pytest.raises(experiment.ExperimentError, match="unknown method 'ppo'"):
        experiment.load(str(bad))
    bad.write_text('name = "x"\ntasks = ["coin"]\nmethods = ["bc"]\nseeds = [0]\nseed = 3\n')
    with pytest.raises(experiment.ExperimentError, match="unknown keys seed"):
        experiment.load(str(bad))
    bad.write_text('name = "x"\ntasks = [\n')
    with pytest.raises(experiment.ExperimentError, match="bad.toml"):
        experiment.load(str(bad))
    # A table key that names no task of the file, or no method, would give its flags to nothing.
    head = 'name = "x"\ntasks = ["coin"]\nmethods = ["bc", "critiq+retry"]\nseeds = [0]\n'
    for table, match in (('[task_flags]\nnav = { bc = "--demos 3" }', "task_flags.nav: not one of the experiment"),
                         ('[task_flags]\ncoin = { bcc = "--demos 3" }', "task_flags.coin.bcc: not a method"),
                         ('[flags]\ncritiq_retry = "--steps 5"', "flags.critiq_retry: not a method"),
                         ('task_flags = "--steps 5"', "task_flags: expected a table"),
                         ('robustness = 50', "robustness: expected a table"),
                         ('head_start = { cion = "head-start-64" }', "head_start.cion: not one of"),
                         ('head_start_critiq_flags = { nav = "--demo-noise 0.6" }', "critiq_flags.nav: not one"),
                         ('[robustness]\nperturb = { drawer = ["obs_noise=0.1"] }', "perturb.drawer: not one of"),
                         ('[ceiling]\norder = { push = "2,1,0" }', "ceiling.order.push: not one of")):
        bad.write_text(head + table + "\n")
        with pytest.raises(experiment.ExperimentError, match=match):
            experiment.load(str(bad))
    # A method of the engine that the file does not run is still a method (its flags lie idle).
    bad.write_text(head + '[flags]\nsac = "--steps 5"\n')
    assert experiment.load(str(bad))["flags"]["sac"] == "--steps 5"


@needs_build
def test_the_experiment_files_load():
    """Their head_start presets are retry_train's head starts (its --list-presets)."""
    assert experiment.load(os.path.join(ROOT, "experiments", "paper.toml"))["name"] == "paper"
    assert experiment.load(os.path.join(ROOT, "experiments", "smoke.toml"))["name"] == "smoke"


def test_config_difference_names_nested_keys():
    have = {"steps": 10, "sac": {"gamma": 0.99, "hidden": [64, 64]}}
    want = {"steps": 600000, "sac": {"gamma": 0.99, "hidden": [256, 256]}}
    assert experiment.config_difference(have, want) == [
        "sac.hidden: [64, 64] here, [256, 256] asked", "steps: 10 here, 600000 asked"]
    # float32 settings as config.json holds them read as the flag was given
    assert experiment.config_difference({"gamma": 0.9900000095367432}, {"gamma": 0.9950000047683716}) == [
        "gamma: 0.99 here, 0.995 asked"]


def test_training_time_sums_finished_runs_and_their_head_starts(tmp_path):
    def final(folder, **kw):
        os.makedirs(folder, exist_ok=True)
        with open(os.path.join(folder, "final.json"), "w") as f:
            json.dump(kw, f)
    final(tmp_path / "nav__retry__0", success_rate=1.0, train_wall_time_s=3600.0)
    final(tmp_path / "nav__critiq+retry__0", success_rate=1.0, train_wall_time_s=1800.0)
    final(tmp_path / "nav__critiq+retry__0" / "critiq", success_rate=0.9, train_wall_time_s=1800.0)
    final(tmp_path / "nav__critiq+retry__1" / "critiq", success_rate=0.9, train_wall_time_s=900.0)  # unfinished
    final(tmp_path / "nav__teacher__test", success_rate=1.0)  # an evaluation: no train time
    assert report.train_hours(str(tmp_path)) == (2.0, 2)
    assert "2.0 hours summed over the 2 finished training runs" in report.train_time_line(
        {"jobs": 2}, str(tmp_path))
    assert "about 1.0 hours at 2 runs at a time" in report.train_time_line({"jobs": 2}, str(tmp_path))
    # A stage copied from the critiq row counts once, as that row.
    final(tmp_path / "nav__critiq__2", success_rate=0.9, train_wall_time_s=1800.0)
    final(tmp_path / "nav__critiq+retry__2", success_rate=1.0, train_wall_time_s=1800.0)
    final(tmp_path / "nav__critiq+retry__2" / "critiq", success_rate=0.9, train_wall_time_s=1800.0)
    (tmp_path / "nav__critiq+retry__2" / "critiq" / "log.txt").write_text("# copied from ../../nav__critiq__2: x\n")
    assert report.train_hours(str(tmp_path)) == (3.0, 4)


@needs_build
def test_a_run_folders_config_reruns_it_exactly(tmp_path):
    for binary, args in (("critiq_train", ["--task", "coin", "--method", "critiq", "--preset", "coin-small"]),
                         ("retry_train", ["--preset", "coin-small", "--method", "retry"])):
        a, b = tmp_path / f"{binary}_a", tmp_path / f"{binary}_b"
        first = subprocess.run([os.path.join(BUILD, binary), *args, "--out", str(a), "--quiet"],
                               capture_output=True, text=True, timeout=300)
        assert first.returncode == 0, first.stderr
        again = subprocess.run([os.path.join(BUILD, binary), "--config", str(a / "config.json"), "--out", str(b),
                                "--quiet"], capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert (a / "config.json").read_text() == (b / "config.json").read_text()
        assert (a / "policy.bin").read_bytes() == (b / "policy.bin").read_bytes()
        untimed = lambda p: {k: v for k, v in json.load(open(p)).items() if not timed(k)}
        assert untimed(a / "final.json") == untimed(b / "final.json")
        # A flag beside --config overrides the file's setting.
        cfg = subprocess.run([os.path.join(BUILD, binary), "--config", str(a / "config.json"), "--seed", "7",
                              "--print-config"], capture_output=True, text=True)
        assert json.loads(cfg.stdout)["seed"] == 7


def test_a_folder_left_before_its_first_checkpoint_restarts_and_one_with_a_checkpoint_resumes(tmp_path):
    """What a vanished node leaves: config.json, a header-only metrics.csv, a log; no checkpoint.
    The runner restarts it (not refused); a folder with a checkpoint resumes; both end with the
    numbers of an uninterrupted run."""
    out = tmp_path / "runs"
    path = write(tmp_path)
    assert run(path, out, "--runs-only").returncode == 0
    want = {n: json.load(open(out / n / "final.json")) for n in ("coin__bc__0", "coin__retry__0")}
    for name in want:
        for f in ("final.json", "policy.bin", "progress.json"):
            os.remove(out / name / f)
        with open(out / name / "metrics.csv") as f:
            header = f.readline()
        (out / name / "metrics.csv").write_text(header)
    # coin__retry__0 with a checkpoint from a run stopped at its first one.
    stopped = subprocess.run(experiment.train_command(BUILD, experiment.load(str(path)), "coin", "retry", 0)
                             + ["--out", str(out / "coin__retry__0"), "--overwrite", "--quiet",
                                "--checkpoint-every-s", "0", "--stop-after-checkpoints", "1"],
                             capture_output=True, text=True)
    assert stopped.returncode == 0, stopped.stderr
    assert (out / "coin__retry__0" / "checkpoint.bin").exists()
    r = run(path, out, "--runs-only")
    assert r.returncode == 0, r.stderr
    assert "2 runs to do, 2 done" in r.stderr
    assert "--resume" in (out / "coin__retry__0" / "log.txt").read_text()
    for name, final in want.items():
        got = json.load(open(out / name / "final.json"))
        assert {k: v for k, v in got.items() if not timed(k)} == {k: v for k, v in final.items() if not timed(k)}, name


HYBRID = """
name = "hybrid"
tasks = ["coin"]
methods = ["critiq+retry"]
seeds = [0]
jobs = 1
report = "{report}"
figures = "{figures}"
[flags]
critiq = "--preset coin-small --iterations 2 --eval-episodes 5"
"critiq+retry" = "--preset coin-small --hidden 64,64 --critic-warmup {warmup} --eval-episodes 5"
[robustness]
methods = []
"""


@needs_build
def test_critiq_then_retry_runs_in_stages_and_resumes_between_them(tmp_path):
    """critiq+retry: its CritiQ stage in critiq/, then ReTRy from that student and its dataset;
    a rerun skips it; a stop between the stages runs only the second; a changed setting of
    either stage is refused by name."""
    out = tmp_path / "runs"
    path = tmp_path / "hybrid.toml"
    text = lambda warmup: HYBRID.format(report=tmp_path / "r.md", figures=tmp_path / "f", warmup=warmup)
    path.write_text(text(300))
    r = run(path, out, "--runs-only")
    assert r.returncode == 0, r.stderr
    run_dir = out / "coin__critiq+retry__0"
    stage = run_dir / "critiq"
    assert (stage / "final.json").exists() and (stage / "dataset" / "student_obs.npy").exists()
    config = json.load(open(run_dir / "config.json"))
    assert config["init_policy"] == str(stage / "policy.bin") and config["bc_dataset"] == str(stage / "dataset")
    assert config["sac"]["critic_hidden"] == [64, 64] and config["critic_warmup"] == 300  # head-start, then flags
    assert json.load(open(run_dir / "final.json"))["method"] == "retry"
    assert "critiq_train" in (stage / "log.txt").read_text() and "retry_train" in (run_dir / "log.txt").read_text()
    before = digest(out)
    assert "0 runs to do, 1 done" in run(path, out, "--runs-only").stderr
    assert digest(out) == before

    # Stopped between the stages: only the ReTRy stage runs again, to the same numbers.
    want = (run_dir / "policy.bin").read_bytes()
    for f in ("final.json", "policy.bin"):
        os.remove(run_dir / f)
    critiq_policy = (stage / "policy.bin").read_bytes()
    r = run(path, out, "--runs-only")
    assert r.returncode == 0, r.stderr
    assert (run_dir / "policy.bin").read_bytes() == want
    assert (stage / "policy.bin").read_bytes() == critiq_policy
    assert (stage / "log.txt").read_text().count("$ ") == 1

    # The experiment moved to another folder (a clone elsewhere): still the same runs.
    moved = tmp_path / "moved"
    os.rename(out, moved)
    assert "0 runs to do, 1 done" in run(path, moved, "--runs-only").stderr
    os.rename(moved, out)

    # A changed setting of the ReTRy stage is refused by name.
    path.write_text(text(400))
    refused = run(path, out, "--runs-only")
    assert refused.returncode == 2 and "critic_warmup: 300 here, 400 asked" in refused.stderr
    # The report has the row.
    path.write_text(text(300))
    assert run(path, out, "--report-only").returncode == 0
    assert "| coin | critiq+retry | 1/1 |" in (tmp_path / "r.md").read_text()
    assert (tmp_path / "f" / "head_start_curves_time.png").stat().st_size > 1000  # with its two parts

    # --overwrite replaces the ReTRy stage only: the CritiQ stage it starts from has not changed.
    path.write_text(text(400))
    r = run(path, out, "--runs-only", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert json.load(open(run_dir / "config.json"))["critic_warmup"] == 400
    assert (stage / "policy.bin").read_bytes() == critiq_policy
    assert (stage / "log.txt").read_text().count("$ ") == 1


@needs_build
def test_critiq_stage_is_copied_from_the_critiq_row_with_the_same_config(tmp_path):
    """With the critiq row in the experiment and finished, critiq+retry's CritiQ stage is that
    row's run copied (the run it would make, bit for bit, without its evaluations); a stage
    with other flags trains its own."""
    out = tmp_path / "runs"
    path = tmp_path / "hybrid.toml"
    text = HYBRID.format(report=tmp_path / "r.md", figures=tmp_path / "f", warmup=300)
    path.write_text(text.replace('methods = ["critiq+retry"]', 'methods = ["critiq", "critiq+retry"]'))
    r = run(path, out, "--runs-only")
    assert r.returncode == 0, r.stderr
    row, stage = out / "coin__critiq__0", out / "coin__critiq+retry__0" / "critiq"
    for f in ("policy.bin", "config.json", "final.json", "dataset/student_obs.npy"):
        assert (stage / f).read_bytes() == (row / f).read_bytes(), f
    assert "copied from ../../coin__critiq__0" in (stage / "log.txt").read_text()
    assert (out / "coin__critiq+retry__0" / "final.json").exists()
    assert "0 runs to do, 2 done" in run(path, out, "--runs-only").stderr

    # Other flags for the stage: it trains itself, and its run differs from the row's.
    path.write_text(path.read_text().replace("[flags]", 'head_start_critiq_flags = "--rollouts 3"\n[flags]'))
    r = run(path, out, "--runs-only", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert "# copied from" not in (stage / "log.txt").read_text()
    assert json.load(open(stage / "config.json"))["rollouts"] == 3
    assert (stage / "policy.bin").read_bytes() != (row / "policy.bin").read_bytes()


@needs_build
def test_head_start_preset_per_task(tmp_path):
    """head_start names a task's preset: head-start's actor is the CritiQ student, head-start-64's
    is fitted to its dataset (no --init-policy), as retry_train --list-presets says; an unknown
    preset is refused by name."""
    path = tmp_path / "h.toml"
    path.write_text('name = "h"\ntasks = ["coin", "drawer"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                    'head_start = { drawer = "head-start-64" }\n')
    e = experiment.load(str(path))
    coin = experiment.train_command(BUILD, e, "coin", "critiq+retry", 0, "F")
    drawer = experiment.train_command(BUILD, e, "drawer", "critiq+retry", 0, "F")
    assert coin[coin.index("--preset") + 1] == "head-start" and "--init-policy" in coin
    assert drawer[drawer.index("--preset") + 1] == "head-start-64" and "--init-policy" not in drawer
    assert drawer[drawer.index("--bc-dataset") + 1] == os.path.join("F", "critiq", "dataset")
    path.write_text('name = "h"\ntasks = ["coin"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                    'head_start = { coin = "head-start-128" }\n')
    with pytest.raises(experiment.ExperimentError, match="head_start.coin: unknown preset 'head-start-128'"):
        experiment.load(str(path))


@needs_build
def test_head_start_critiq_flags_reach_only_the_critiq_stage(tmp_path):
    """head_start_critiq_flags (a string, or a table by task) go after the critiq method's flags
    in critiq+retry's CritiQ stage, and nowhere else."""
    path = tmp_path / "h.toml"
    path.write_text('name = "h"\ntasks = ["coin"]\nmethods = ["critiq", "critiq+retry"]\nseeds = [0]\n'
                    'head_start_critiq_flags = "--label-discount 1"\n[flags]\ncritiq = "--rollouts 4"\n')
    e = experiment.load(str(path))
    (stage, critiq), (_, retry) = experiment.run_stages(BUILD, e, "coin", "critiq+retry", 0, "F")
    assert stage == os.path.join("F", "critiq")
    assert critiq[-4:] == ["--rollouts", "4", "--label-discount", "1"]
    assert "--label-discount" not in retry
    assert "--label-discount" not in experiment.train_command(BUILD, e, "coin", "critiq", 0)
    # A table by task: only that task's stage gets them.
    path.write_text('name = "h"\ntasks = ["coin", "drawer"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                    'head_start_critiq_flags = { drawer = "--demo-noise 0.6" }\n')
    e = experiment.load(str(path))
    (_, drawer), _ = experiment.run_stages(BUILD, e, "drawer", "critiq+retry", 0, "F")
    (_, coin), _ = experiment.run_stages(BUILD, e, "coin", "critiq+retry", 0, "F")
    assert drawer[-2:] == ["--demo-noise", "0.6"] and "--demo-noise" not in coin
    for bad in ("1", "{ drawer = 1 }"):
        path.write_text('name = "h"\ntasks = ["coin"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                        f'head_start_critiq_flags = {bad}\n')
        with pytest.raises(experiment.ExperimentError, match="head_start_critiq_flags: expected a string"):
            experiment.load(str(path))


VARIANTS = """
name = "v"
tasks = ["coin", "drawer"]
methods = ["bc", "bc-long", "bc-steps", "critiq+retry-quick"]
seeds = [0]
report = "{report}"
figures = "{figures}"
[flags]
bc = "--demos 3 --bc-steps 40 --val-episodes 2 --eval-episodes 5"
[variants.bc-long]
method = "bc"
flags = "--bc-steps 80"
tasks = ["coin"]
about = "twice the BC steps"
[variants.bc-steps]
method = "bc"
flags = "--bc-steps {{n}} --retrain"
grid = {{ n = [20, 60] }}
tasks = ["coin"]
[variants."critiq+retry-quick"]
method = "critiq+retry"
flags = "--steps 3000"
head_start_critiq_flags = "--iterations 1"
task_flags = {{ drawer = "--rounds 3" }}
"""


def test_variants_are_rows_of_a_method_plus_flags_and_grids_give_one_row_per_point(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text(VARIANTS.format(report=tmp_path / "r.md", figures=tmp_path / "f"))
    e = experiment.load(str(path), check_presets=False)
    assert e["methods"] == ["bc", "bc-long", "bc-steps-n20", "bc-steps-n60", "critiq+retry-quick"]
    assert [runs.base_method(m) for m in e["methods"]] == ["bc", "bc", "bc", "bc", "critiq+retry"]
    assert experiment.row_tasks(e, "bc-long") == ["coin"] and experiment.row_tasks(e, "bc") == ["coin", "drawer"]
    # A variant's flags come after the method's and replace what they give again.
    cmd = experiment.train_command(BUILD, e, "coin", "bc-long", 0)
    assert cmd[cmd.index("--method") + 1] == "bc" and cmd.count("--bc-steps") == 1
    assert cmd[cmd.index("--bc-steps") + 1] == "80" and cmd[cmd.index("--demos") + 1] == "3"
    n60 = experiment.train_command(BUILD, e, "coin", "bc-steps-n60", 0)
    assert n60[n60.index("--bc-steps") + 1] == "60" and "--retrain" in n60
    assert runs.merge_flags(["--pool", "--x", "1"], ["--no-pool"]) == ["--x", "1", "--no-pool"]
    assert runs.merge_flags(["--perturb", "a", "--perturb", "b"], ["--y"]) == ["--perturb", "a", "--perturb", "b", "--y"]
    assert e["rows"]["bc-long"]["about"] == "twice the BC steps"
    assert "| bc-long | bc | `--bc-steps 80` | coin | twice the BC steps |" in report.variants_table(e)
    assert "| bc-steps-n20 | bc | `--bc-steps 20 --retrain` | coin |  |" in report.variants_table(e)
    assert ("| critiq+retry-quick | critiq+retry | `--steps 3000`; drawer also `--rounds 3`; CritiQ stage "
            "`--iterations 1` |") in report.variants_table(e)
    # Refused by name.
    head = 'name = "x"\ntasks = ["coin"]\nmethods = ["bc", "{row}"]\nseeds = [0]\n[variants.{name}]\n'
    for name, body, match in (
            ("paper", 'method = "critiq"', "a variant's name is its method's, a dash and a label"),
            ("critiq-x", 'method = "bc"', "a variant's name is its method's"),
            ("bc-x", 'method = "ppo"', "method: expected one of"),
            ("bc-x", 'method = "bc"\nflag = "--demos 3"', "unknown keys flag"),
            ("bc-x", 'method = "bc"\ntasks = ["nav"]', "task 'nav' is not one of the experiment's tasks"),
            ("bc-x", 'method = "bc"\ngrid = { n = [1, 2] }', "grid key\\(s\\) n appear in no flags"),
            ("bc-x", 'method = "bc"\nflags = "--bc-steps {n} --seed {m}"\ngrid = { n = [1] }', "cannot fill in"),
            ("bc-x", 'method = "bc"\nflags = "--seed {n}"\ngrid = { n = ["a b"] }', "gives the row name 'bc-x-na b'"),
            ("bc-x", 'method = "bc"\nhead_start_critiq_flags = "--iterations 1"', "only a head start")):
        bad = tmp_path / "bad.toml"
        bad.write_text(head.format(row=name, name=name) + body + "\n")
        with pytest.raises(experiment.ExperimentError, match=match):
            experiment.load(str(bad), check_presets=False)
    bad.write_text('name = "x"\ntasks = ["coin"]\nmethods = ["bc-y"]\nseeds = [0]\n')
    with pytest.raises(experiment.ExperimentError, match="unknown method 'bc-y'.*a variant the file"):
        experiment.load(str(bad), check_presets=False)


@needs_build
def test_a_head_start_variant_has_its_stages_and_its_critiq_flags(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text(VARIANTS.format(report=tmp_path / "r.md", figures=tmp_path / "f"))
    e = experiment.load(str(path))
    (stage, critiq), (_, retry) = experiment.run_stages(BUILD, e, "drawer", "critiq+retry-quick", 0, "F")
    assert stage == os.path.join("F", "critiq") and critiq[-2:] == ["--iterations", "1"]
    assert retry[retry.index("--preset") + 1] == "head-start" and retry[-4:] == ["--steps", "3000", "--rounds", "3"]
    assert "--rounds" not in experiment.run_stages(BUILD, e, "coin", "critiq+retry-quick", 0, "F")[1][1]
    # A variant's folder of a head start is checked with its stage, as critiq+retry's is.
    folder = tmp_path / "drawer__critiq+retry-quick__0"
    (folder / "critiq").mkdir(parents=True)
    (folder / "final.json").write_text("{}")
    assert "critiq/" in (experiment.damage(str(folder)) or "")


@needs_build
def test_variant_rows_run_skip_refuse_and_report_as_methods_do(tmp_path):
    out = tmp_path / "runs"
    path = tmp_path / "v.toml"
    text = VARIANTS.format(report=tmp_path / "r.md", figures=tmp_path / "f")
    text = text.replace('methods = ["bc", "bc-long", "bc-steps", "critiq+retry-quick"]', 'methods = ["bc", "bc-steps"]')
    text = text[:text.index('[variants."critiq+retry-quick"]')]
    path.write_text(text.replace('tasks = ["coin", "drawer"]', 'tasks = ["coin"]'))
    r = run(path, out)
    assert r.returncode == 0, r.stderr
    assert "3 runs to do" in r.stderr
    for name, steps in (("coin__bc__0", 40), ("coin__bc-steps-n20__0", 20), ("coin__bc-steps-n60__0", 60)):
        assert json.load(open(out / name / "config.json"))["bc_steps"] == steps
        assert (out / name / "final.json").exists()
    text_report = (tmp_path / "r.md").read_text()
    assert "## Variants" in text_report and "| coin | bc-steps-n60 | 1/1 |" in text_report
    assert "0 runs to do, 3 done" in run(path, out, "--runs-only").stderr
    # A variant's flag changed: that row is refused by name.
    path.write_text(path.read_text().replace("n = [20, 60]", "n = [20, 70]").replace("--bc-steps {n}", "--bc-steps {n}"))
    changed = run(path, out, "--runs-only")
    assert changed.returncode == 0 and "1 runs to do, 2 done" in changed.stderr  # n70 is a new row
    path.write_text(path.read_text().replace('flags = "--bc-steps {n} --retrain"', 'flags = "--bc-steps {n}"'))
    refused = run(path, out, "--runs-only")
    assert refused.returncode == 2 and "coin__bc-steps-n20__0:" in refused.stderr


def test_a_variants_effect_is_its_success_minus_its_baselines_seed_by_seed(tmp_path):
    path = tmp_path / "a.toml"
    path.write_text('name = "a"\ntasks = ["drawer", "nav"]\nmethods = ["critiq-paper", "critiq-paper-ema"]\n'
                    'seeds = [0, 1, 2]\n[variants.critiq-paper]\nmethod = "critiq"\nflags = "--ema 0"\n'
                    '[variants.critiq-paper-ema]\nmethod = "critiq"\nflags = "--ema 0.995"\nbaseline = "critiq-paper"\n'
                    '[ceiling]\noptions = { drawer = [4, 5] }\n')
    e = experiment.load(str(path), check_presets=False)
    root = tmp_path / "runs"
    for row, values in (("critiq-paper", [0.5, 0.6, 0.7]), ("critiq-paper-ema", [0.7, 0.9, None])):
        for seed, v in enumerate(values):
            if v is not None:
                (root / f"drawer__{row}__{seed}").mkdir(parents=True)
                (root / f"drawer__{row}__{seed}" / "final.json").write_text(json.dumps({"success_rate": v}))
    table = report.effects_table(e, str(root))
    assert "| drawer | critiq-paper-ema | critiq-paper | 2 | +0.25 ± " in table and "+0.20, +0.30 |" in table
    assert "| nav | critiq-paper-ema | critiq-paper | 0 | not run yet | - |" in table
    # The teacher and the ceiling at each other option count are evaluation rows of their own.
    jobs = experiment.evaluation_jobs(e, BUILD, str(root))
    labels = [label for label, _, _ in jobs]
    assert labels == ["drawer teacher", "drawer ceiling", "drawer teacher-n4", "drawer ceiling-n4", "drawer teacher-n5",
                      "drawer ceiling-n5", "nav teacher", "nav ceiling"]
    n5 = dict((label, cmd) for label, _, cmd in jobs)["drawer ceiling-n5"]
    assert n5[n5.index("--options") + 1] == "5" and n5[n5.index("--policy") + 1] == "searcher"
    assert "| drawer | ceiling-n5 | 0/1 |" in report.summary_table(e, str(root))
    bad = tmp_path / "b.toml"
    bad.write_text(path.read_text().replace('baseline = "critiq-paper"', 'baseline = "critiq"'))
    with pytest.raises(experiment.ExperimentError, match="baseline 'critiq' is not a row of the experiment"):
        experiment.load(str(bad), check_presets=False)
    bad.write_text(path.read_text().replace("drawer = [4, 5]", "drawer = [1]"))
    with pytest.raises(experiment.ExperimentError, match="ceiling.options.drawer: expected a list of option counts"):
        experiment.load(str(bad), check_presets=False)


LEARNED = """
name = "learned"
tasks = ["coin"]
methods = ["bc-learned", "sac-teacher"]
seeds = [0]
jobs = 2
report = "{report}"
figures = "{figures}"
[variants.sac-teacher]
method = "sac"
flags = "--preset coin-small --view teacher --hindsight --steps 3000 --warmup 1000 --rounds 1 --eval-episodes 5 --val-episodes 2"
about = "a learned coin teacher"
[variants.bc-learned]
method = "bc"
flags = "--demos 3 --bc-steps 40 --val-episodes 2 --eval-episodes 5"
teacher = "sac-teacher"
about = "BC from it"
[robustness]
episodes = 5
methods = ["sac-teacher"]
perturb = {{ coin = ["random_starts=3", "searcher"] }}
"""


@needs_build
def test_a_variant_learns_from_a_learned_teachers_run_which_goes_first(tmp_path):
    path = tmp_path / "l.toml"
    path.write_text(LEARNED.format(report=tmp_path / "r.md", figures=tmp_path / "f"))
    e = experiment.load(str(path))
    stages = experiment.run_stages(BUILD, e, "coin", "bc-learned", 0, str(tmp_path / "runs" / "coin__bc-learned__0"))
    cmd = stages[-1][1]
    assert cmd[cmd.index("--teacher") + 1] == str(tmp_path / "runs" / "coin__sac-teacher__0" / "policy.bin")
    assert "--teacher" not in experiment.run_stages(BUILD, e, "coin", "sac-teacher", 0, "F")[-1][1]
    out = tmp_path / "runs"
    r = run(path, out, "--runs-only")
    assert r.returncode == 0, r.stderr
    # The teacher ran first, though the file lists it second; the student read its policy.bin.
    assert r.stderr.index("teachers' runs: 1/1 done") < r.stderr.index("runs: 1/1 done, 0 failed, ")
    config = json.load(open(out / "coin__bc-learned__0" / "config.json"))
    assert config["teacher"] == str(out / "coin__sac-teacher__0" / "policy.bin")
    assert "| bc-learned | bc | `--demos 3 --bc-steps 40 --val-episodes 2 --eval-episodes 5 --teacher sac-teacher's run` |" \
        in report.variants_table(e)
    # The report: the teacher's row, and the teacher from random starts.
    r = run(path, out)
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "r.md").read_text()
    assert "| sac-teacher | 1 | " in text and "random_starts_3" in text and "| searcher |" in text
    assert json.load(open(out / "coin__sac-teacher__0" / "robust" / "random_starts_3" / "final.json"))["random_start_steps"] == 3
    # The teacher as the realizable searcher: evaluate's searcher with the run's policy.bin as its teacher.
    searcher = json.load(open(out / "coin__sac-teacher__0" / "robust" / "searcher" / "final.json"))
    assert searcher["policy"].startswith("searcher")
    assert json.load(open(out / "coin__sac-teacher__0" / "robust" / "searcher" / "command.json"))[:6] == \
        ["--task", "coin", "--policy", "searcher", "--teacher", os.path.join("..", "..", "policy.bin")]
    # The folders moved elsewhere still hold what the file asks (the teacher's path compared as
    # the folder beside it).
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    assert "0 runs to do, 2 done" in run(path, moved, "--runs-only").stderr
    # The student's folder records the teacher's policy.bin it learnt from; a teacher changed since
    # (here: another policy.bin in its place) makes the student's run refused by name, and redone
    # with --overwrite; so does a teacher's run that is itself to be redone.
    record = (out / "coin__bc-learned__0" / "teacher.sha256").read_text().strip()
    assert record == experiment.file_hash(out / "coin__sac-teacher__0" / "policy.bin")
    changed = tmp_path / "changed"
    shutil.copytree(out, changed)
    shutil.copy(changed / "coin__bc-learned__0" / "policy.bin", changed / "coin__sac-teacher__0" / "policy.bin")
    todo, skipped, refused, _ = experiment.plan_runs(e, BUILD, str(changed), False)
    assert (todo, skipped) == ([], 1)
    assert refused == ["coin__bc-learned__0: teacher: ../coin__sac-teacher__0/policy.bin is not the policy.bin "
                       "this run learnt from"]
    todo, skipped, refused, _ = experiment.plan_runs(e, BUILD, str(changed), True)
    assert [item[0] for item in todo] == ["coin__bc-learned__0"] and refused == []
    assert not (changed / "coin__bc-learned__0" / "final.json").exists()
    assert not (changed / "coin__bc-learned__0" / "teacher.sha256").exists()
    assert experiment.teacher_changed(e, "coin__bc-learned__0", str(out / "coin__bc-learned__0"),
                                      {"coin__sac-teacher__0"}) == "teacher: its run coin__sac-teacher__0 is to be redone"
    # A student whose teacher's run has not finished is held back, naming that run.
    os.remove(moved / "coin__sac-teacher__0" / "final.json")
    item = ("coin__bc-learned__0", str(moved / "coin__bc-learned__0"), ["cmd"])
    assert experiment.ready(e, [item]) == ([], [(item[0], str(moved / "coin__sac-teacher__0"))])
    there = ("coin__bc-learned__0", str(out / "coin__bc-learned__0"), ["cmd"])
    assert experiment.ready(e, [there]) == ([there], [])
    # Refused by name: a teacher that is no row of the experiment, or not a teacher-less sac row.
    head = LEARNED.format(report=tmp_path / "r.md", figures=tmp_path / "f")
    bad = tmp_path / "bad.toml"
    bad.write_text(head.replace('teacher = "sac-teacher"', 'teacher = "sac-other"'))
    with pytest.raises(experiment.ExperimentError, match="teacher 'sac-other' is not a row of the experiment"):
        experiment.load(str(bad))
    bad.write_text(head.replace('methods = ["bc-learned", "sac-teacher"]', 'methods = ["bc-learned", "sac-teacher", "bc-t"]')
                   + '[variants.bc-t]\nmethod = "bc"\nteacher = "bc-learned"\n')
    with pytest.raises(experiment.ExperimentError, match="a teacher is a row of method sac"):
        experiment.load(str(bad))
