"""The sweep launcher on a tiny real sweep: runs, skips finished runs, survives a failing run, sets a
damaged run aside and redoes it."""
import json
import os
import re
import subprocess

from conftest import BUILD, SWEEP, needs_build

from critiq_retry import sweep

TINY = ["--hidden", "16", "--bc-steps", "50", "--train-steps", "20", "--disc-steps", "20",
        "--iterations", "1", "--rollouts", "2", "--val-episodes", "2", "--eval-episodes", "3"]


def run_sweep(out, *args):
    cmd = [*SWEEP, "--out", str(out), "--jobs", "2", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@needs_build
def test_tiny_sweep_runs_then_skips(tmp_path):
    r = run_sweep(tmp_path, "--tasks", "coin", "--methods", "bc,critiq", "--seeds", "0,1",
                  "--", *TINY)
    assert r.returncode == 0, r.stderr
    for m in ("bc", "critiq"):
        for s in (0, 1):
            final = json.load(open(tmp_path / f"coin__{m}__{s}" / "final.json"))
            assert final["method"] == m and final["seed"] == s
            assert 0.0 <= final["success_rate"] <= 1.0
    assert "4/4 runs finished" in r.stdout
    again = run_sweep(tmp_path, "--tasks", "coin", "--methods", "bc,critiq", "--seeds", "0,1",
                      "--", *TINY)
    assert again.returncode == 0
    assert "4 runs already done, skipped" in again.stderr
    assert "0/0 runs finished, 4 skipped" in again.stdout
    # Other flags for finished runs: refused, named, nothing rerun; --overwrite reruns them.
    other = [*TINY[:-2], "--eval-episodes", "4"]
    before = (tmp_path / "coin__bc__0" / "final.json").read_bytes()
    refused = run_sweep(tmp_path, "--tasks", "coin", "--methods", "bc", "--seeds", "0", "--", *other)
    assert refused.returncode == 2
    assert "coin__bc__0: eval_episodes: 3 here, 4 asked" in refused.stderr
    assert (tmp_path / "coin__bc__0" / "final.json").read_bytes() == before
    redo = run_sweep(tmp_path, "--tasks", "coin", "--methods", "bc", "--seeds", "0", "--overwrite", "--", *other)
    assert redo.returncode == 0, redo.stderr
    assert json.load(open(tmp_path / "coin__bc__0" / "final.json"))["episodes"] == 4


@needs_build
def test_a_failing_run_is_reported_and_the_rest_finish(tmp_path):
    # --options 6 is valid for coin (2..6) and not for push (2..5).
    r = run_sweep(tmp_path, "--tasks", "coin,push", "--methods", "bc", "--seeds", "0",
                  "--", *TINY, "--options", "6")
    assert r.returncode == 1
    assert "push__bc__0 failed" in r.stderr
    assert "number of options must be in 2..5" in r.stderr  # the log's tail
    assert (tmp_path / "coin__bc__0" / "final.json").exists()
    assert not (tmp_path / "push__bc__0" / "final.json").exists()


def test_resume_when_a_checkpoint_exists(tmp_path):
    folder = tmp_path / "drawer__retry__0"
    folder.mkdir()
    cmd = sweep.command("build", "drawer", "retry", 0, str(folder), [], "", "")
    assert "--overwrite" in cmd and "--resume" not in cmd
    (folder / "checkpoint.bin").write_bytes(b"x")
    cmd = sweep.command("build", "drawer", "retry", 0, str(folder), ["--x"], "",
                        "--steps 9 --threads 2 --rounds 3")
    # The run's settings come from its checkpoint: only execution flags go with --resume.
    assert cmd == ["build/retry_train", "--resume", str(folder), "--quiet", "--threads", "2"]
    assert sweep.command("b", "coin", "bc", 3, "f", ["--demos", "5"], "--lr 0.01", "")[-2:] == [
        "--demos", "5"]


def test_unknown_method_is_refused(tmp_path):
    r = run_sweep(tmp_path, "--methods", "bc,gail")
    assert r.returncode == 2
    assert "unknown method 'gail'" in r.stderr


@needs_build
def test_a_killed_rl_run_is_resumed_to_the_end(tmp_path):
    folder = tmp_path / "coin__sac__0"
    train = [os.path.join(BUILD, "retry_train"), "--task", "coin", "--method", "sac", "--seed", "0",
             "--steps", "600", "--rounds", "3", "--warmup", "100", "--batch", "16",
             "--hidden", "8", "--val-episodes", "2", "--eval-episodes", "2", "--out", str(folder),
             "--quiet", "--checkpoint-every-s", "0", "--stop-after-checkpoints", "1"]
    subprocess.run(train, check=True, capture_output=True, timeout=120)
    assert (folder / "checkpoint.bin").exists() and not (folder / "final.json").exists()
    r = run_sweep(tmp_path, "--tasks", "coin", "--methods", "sac", "--seeds", "0",
                  "--rl-flags", "--steps 600 --rounds 3 --threads 1")
    assert r.returncode == 0, r.stderr
    assert json.load(open(folder / "final.json"))["train_env_steps"] == 600
    assert "--resume" in (folder / "log.txt").read_text()


@needs_build
def test_a_damaged_run_is_set_aside_and_redone(tmp_path):
    args = ("--tasks", "coin", "--methods", "bc", "--seeds", "0", "--", *TINY)
    assert run_sweep(tmp_path, *args).returncode == 0
    folder = tmp_path / "coin__bc__0"
    policy = (folder / "policy.bin").read_bytes()
    metrics = folder / "metrics.csv"
    metrics.write_text(metrics.read_text().splitlines()[0] + "\n")
    r = run_sweep(tmp_path, *args)
    assert r.returncode == 0, r.stderr
    assert re.search(rf"{re.escape(str(folder))}: damaged \(metrics.csv has no rows\); moved to "
                     rf"{re.escape(str(tmp_path))}/\.damaged/coin__bc__0\.\d{{8}}-\d{{6}}; redoing it\n", r.stderr)
    assert "1/1 runs finished, 0 skipped" in r.stdout
    assert (folder / "policy.bin").read_bytes() == policy
    assert len(os.listdir(tmp_path / ".damaged")) == 1
