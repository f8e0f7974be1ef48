"""runs.py: run folder names, the preset facts read from the binaries (once per build folder),
which say which presets are head starts and which of them take --init-policy, and whether a
finished folder is whole (each kind of damage named, on copies of committed runs), held by a
live trainer, and set aside."""
import fcntl
import json
import os
import re
import shutil
import stat

import pytest
from conftest import BUILD, ROOT, needs_build

from critiq_retry import experiment, runs


def test_run_names_round_trip():
    assert runs.run_name("nav", "critiq+retry", 2) == "nav__critiq+retry__2"
    assert runs.parse_run_name("nav__critiq+retry__2") == ("nav", "critiq+retry", "2")
    assert runs.parse_run_name("report") is None and runs.parse_run_name("a__b") is None


def fake_build(folder, presets_json):
    """A build folder whose retry_train prints `presets_json` for --list-presets and counts its calls."""
    os.makedirs(folder, exist_ok=True)
    binary = os.path.join(folder, runs.RETRY_TRAIN)
    with open(binary, "w") as f:
        f.write(f"#!/bin/sh\necho x >> '{folder}/calls'\ncat <<'EOF'\n{presets_json}\nEOF\n")
    os.chmod(binary, os.stat(binary).st_mode | stat.S_IXUSR)
    return str(folder)


def test_head_starts_come_from_the_presets_and_are_read_once(tmp_path):
    build = fake_build(tmp_path / "build", '{"bc": {"doc": "", "settings": {"bc_weight": 1.0}},'
                                           ' "fitted": {"doc": "", "settings": {"bc_weight": 2, "init_bc_steps": 5}},'
                                           ' "plain": {"doc": "", "settings": {"steps": 3, "sac": {"hidden": [8]}}}}')
    assert runs.head_starts(build) == {"bc": True, "fitted": False}
    assert runs.presets(build)["plain"]["settings"]["sac"] == {"hidden": [8]}
    assert open(os.path.join(build, "calls")).read() == "x\n"  # one process for the three reads
    cmd = runs.train_command(build, "coin", "critiq+retry", 0, 7, ["--steps", "9"], "fitted", "F")
    assert cmd == [os.path.join(build, "retry_train"), "--task", "coin", "--method", "retry", "--seed", "0",
                   "--eval-seed", "7", "--preset", "fitted", "--bc-dataset", os.path.join("F", "critiq", "dataset"),
                   "--steps", "9"]
    with pytest.raises(runs.RunError, match="unknown head-start preset 'plain' \\(expected bc, fitted\\)"):
        runs.train_command(build, "coin", "critiq+retry", 0, 7, [], "plain", "F")


def test_a_missing_binary_is_named(tmp_path):
    with pytest.raises(runs.RunError, match="retry_train: no such binary .*--build or \\$CRITIQ_BUILD"):
        runs.head_starts(str(tmp_path))
    path = tmp_path / "h.toml"
    path.write_text('name = "h"\ntasks = ["coin"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                    'head_start = { coin = "head-start" }\n')
    with pytest.raises(runs.RunError, match="no such binary"):
        experiment.load(str(path), str(tmp_path))
    assert experiment.load(str(path), str(tmp_path), check_presets=False)["head_start"] == {"coin": "head-start"}


@needs_build
def test_the_builds_head_starts():
    """head-start starts ReTRy's actor from the CritiQ student; head-start-64 fits its own first."""
    assert runs.head_starts(BUILD) == {"head-start": True, "head-start-64": False}
    assert runs.presets(BUILD, runs.CRITIQ_TRAIN)["coin-small"]["settings"]["task"] == "coin"


# --- whether a finished folder is whole (issue 46) -----------------------------------------

PAPER = os.path.join(ROOT, "results", "paper")  # committed runs: whole, as the trainers wrote them


def copy_run(tmp_path, name):
    """A committed run folder of results/paper copied into tmp_path (without its evaluations)."""
    dest = tmp_path / name
    shutil.copytree(os.path.join(PAPER, name), dest, ignore=shutil.ignore_patterns(runs.ROBUST))
    return dest


def edit_json(path, **changes):
    value = json.loads(path.read_text())
    for k, v in changes.items():
        if v is None:
            value.pop(k)
        else:
            value[k] = v
    path.write_text(json.dumps(value))


def cut(path, keep):
    path.write_bytes(path.read_bytes()[:keep])


def test_each_kind_of_damage_is_named(tmp_path):
    """A finished training run is whole when config.json parses, final.json has a finished run's
    fields, metrics.csv has a row and policy.bin loads; each damage is named in words."""
    assert experiment.damage(str(copy_run(tmp_path, "drawer__bc__1"))) is None
    header = lambda p: p.write_text(p.read_text().splitlines()[0] + "\n")
    cases = [
        (lambda d: cut(d / "final.json", 40), "final.json is not JSON"),
        (lambda d: (d / "final.json").write_text(""), "final.json is not JSON"),
        (lambda d: (d / "final.json").write_bytes(b"\xff\xfe{}"), "final.json is not JSON"),
        (lambda d: (d / "final.json").write_text("[0.5]"), "final.json is not a JSON object"),
        (lambda d: edit_json(d / "final.json", success_rate=None, episodes=None),
         "final.json lacks episodes, success_rate"),
        (lambda d: edit_json(d / "final.json", success_rate=1.5), "final.json: success_rate is not a rate in [0, 1] (1.5)"),
        (lambda d: edit_json(d / "final.json", success_rate="0.5"),
         'final.json: success_rate is not a rate in [0, 1] ("0.5")'),
        (lambda d: edit_json(d / "final.json", episodes=0), "final.json: episodes is not a positive count (0)"),
        (lambda d: os.remove(d / "config.json"), "config.json is missing"),
        (lambda d: cut(d / "config.json", 100), "config.json is not JSON"),
        (lambda d: os.remove(d / "metrics.csv"), "metrics.csv is missing"),
        (lambda d: header(d / "metrics.csv"), "metrics.csv has no rows"),
        (lambda d: cut(d / "metrics.csv", os.path.getsize(d / "metrics.csv") - 10),
         "metrics.csv is malformed (line 2 has 16 fields, the header 17)"),
        (lambda d: (d / "metrics.csv").write_text(""), "metrics.csv is malformed (empty)"),
        (lambda d: os.remove(d / "policy.bin"), "policy.bin is missing"),
        (lambda d: cut(d / "policy.bin", 1000), "policy.bin does not load (truncated policy file)"),
        (lambda d: (d / "policy.bin").write_bytes(b"\0" * 64), "policy.bin does not load (not a policy file)"),
        (lambda d: (cut(d / "final.json", 40), os.remove(d / "policy.bin")),
         "final.json is not JSON; policy.bin is missing"),
    ]
    for i, (damage, words) in enumerate(cases):
        folder = copy_run(tmp_path / str(i), "drawer__bc__1")
        damage(folder)
        assert experiment.damage(str(folder)) == words, words
    # Not finished is not damage: the runner resumes or restarts it as before.
    folder = copy_run(tmp_path / "unfinished", "drawer__bc__1")
    os.remove(folder / "final.json")
    os.remove(folder / "policy.bin")
    assert experiment.damage(str(folder)) is None
    # runs.py takes the reader of policy.bin from its caller: whatever it raises is damage.
    def refuse(path):
        raise KeyError(7)
    assert runs.run_damage(str(copy_run(tmp_path / "reader", "drawer__bc__1")), refuse) == \
        "policy.bin does not load (7)"


def test_a_head_starts_critiq_stage_is_checked_too(tmp_path):
    run = copy_run(tmp_path, "drawer__critiq+retry__0")
    assert experiment.damage(str(run)) is None  # no dataset/: results/ keeps none in git
    os.remove(run / "critiq" / "policy.bin")
    assert experiment.damage(str(run)) == "critiq/policy.bin is missing"
    # Stopped between its stages: the finished stage is checked, the unfinished run is not.
    run = copy_run(tmp_path / "between", "drawer__critiq+retry__0")
    os.remove(run / "final.json")
    assert experiment.damage(str(run)) is None
    cut(run / "critiq" / "final.json", 10)
    assert experiment.damage(str(run)) == "critiq/final.json is not JSON"


def test_an_evaluation_needs_only_a_whole_final_json(tmp_path):
    row = copy_run(tmp_path, "drawer__teacher__test")
    assert not (row / "policy.bin").exists() and experiment.damage(str(row)) is None
    cut(row / "final.json", 30)
    assert experiment.damage(str(row)) == "final.json is not JSON"
    robust = os.path.join(PAPER, "drawer__bc__1", "robust", "obs_noise_0.0025")
    assert runs.evaluation_damage(robust) is None
    shutil.copytree(robust, tmp_path / "robust")
    edit_json(tmp_path / "robust" / "final.json", success_rate=None)
    assert runs.evaluation_damage(str(tmp_path / "robust")) == "final.json lacks success_rate"


def test_every_committed_run_is_whole():
    """The check asks nothing of a finished run that results/paper's runs lack (their dataset/,
    live.bin and progress.json are not in git): the runner never sets a good run aside."""
    checked = 0
    for name in sorted(os.listdir(PAPER)):
        folder = os.path.join(PAPER, name)
        if runs.parse_run_name(name) is None or not runs.finished(folder):
            continue
        assert experiment.damage(folder) is None, name
        robust = os.path.join(folder, runs.ROBUST)
        for label in sorted(os.listdir(robust)) if os.path.isdir(robust) else []:
            assert runs.evaluation_damage(os.path.join(robust, label)) is None, (name, label)
        checked += 1
    assert checked >= 60


def test_a_damaged_folder_is_moved_aside_unless_a_trainer_holds_it(tmp_path, capsys):
    root = tmp_path / "results"
    folder = copy_run(root, "drawer__bc__1")
    os.remove(folder / "policy.bin")
    damaged = [(str(folder), experiment.damage(str(folder)))]
    # Held as a trainer holds it (an exclusive flock on .lock, its pid in it): never moved.
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("4242\n")
        lock.flush()
        assert runs.holder(str(folder)) == "4242"
        assert experiment.set_aside(str(root), damaged) == [str(folder)]
    assert capsys.readouterr().err == (f"{folder}: damaged (policy.bin is missing); a running trainer holds it "
                                       "(pid 4242): left as it is, not redone now\n")
    assert (folder / "final.json").exists()
    # Released (the trainer gone): moved to RESULTS/.damaged/<name>.<time>/, whole as it was.
    assert runs.holder(str(folder)) is None
    before = sorted(os.listdir(folder))
    assert experiment.set_aside(str(root), damaged) == []
    err = capsys.readouterr().err
    m = re.fullmatch(rf"{re.escape(str(folder))}: damaged \(policy.bin is missing\); moved to "
                     rf"({re.escape(str(root))}/\.damaged/drawer__bc__1\.\d{{8}}-\d{{6}}); redoing it\n", err)
    assert m, err
    assert not folder.exists() and sorted(os.listdir(m.group(1))) == before
    # A second one in the same second gets its own folder.
    again = copy_run(root, "drawer__bc__1")
    moved = runs.set_aside(str(root), str(again))
    assert moved != m.group(1) and os.path.isdir(moved) and not again.exists()


def test_a_folder_a_live_trainer_holds_is_neither_cleared_nor_started(tmp_path):
    """begin_job refuses a training run's folder held by a live trainer (a second runner, or a
    trainer started by hand) before launch_command could clear or resume it; released, it goes on."""
    folder = tmp_path / "drawer__bc__0"
    folder.mkdir()
    (folder / "config.json").write_text("{}")  # a run killed before its first checkpoint: would be cleared
    cmd = [os.path.join(BUILD, "critiq_train"), "--task", "drawer", "--method", "bc", "--out", str(folder),
           "--threads", "1"]
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("4242\n")
        lock.flush()
        with pytest.raises(OSError, match="in use by a running trainer \\(pid 4242\\): not started"):
            runs.begin_job(str(folder), cmd)
        assert (folder / "config.json").read_text() == "{}"
    assert runs.begin_job(str(folder), cmd) == (cmd, str(folder))
    assert not (folder / "config.json").exists()
