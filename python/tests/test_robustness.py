"""robustness.py on a real trained policy: one evaluation per perturbation, skipped once done."""
import json
import os
import subprocess
import sys

import pytest
from conftest import BUILD, needs_build

from critiq_retry import robustness

SCRIPT = [sys.executable, "-m", "critiq_retry.robustness"]


def test_labels():
    assert robustness.label("drawer_friction=4") == "drawer_friction_4"
    assert robustness.label("obs_noise=0.1,actuator_gain=2") == "obs_noise_0.1+actuator_gain_2"


@needs_build
def test_evaluates_each_perturbation_then_skips(tmp_path):
    run = tmp_path / "coin__bc__0"
    train = [os.path.join(BUILD, "critiq_train"), "--task", "coin", "--method", "bc", "--seed", "0",
             "--hidden", "16", "--bc-steps", "50", "--val-episodes", "2", "--eval-episodes", "3",
             "--out", str(run), "--quiet"]
    subprocess.run(train, check=True, capture_output=True, timeout=120)
    (tmp_path / "coin__bc__1").mkdir()  # unfinished: no policy, ignored
    cmd = [*SCRIPT, str(tmp_path), "--episodes", "5", "--jobs", "2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for spec in robustness.PERTURBATIONS["coin"]:
        final = json.load(open(run / "robust" / robustness.label(spec) / "final.json"))
        assert final["episodes"] == 5
        assert final["seed"] == json.load(open(run / "final.json"))["eval_seed"]
        key, value = spec.split("=")
        assert final["perturb"][key] == float(value)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert "0/0 evaluations done" in again.stdout
    # --reeval adds the unchanged evaluation, the same numbers as the run's own test episodes.
    cmd3 = [*SCRIPT, str(tmp_path), "--episodes", "3", "--reeval-only"]
    r = subprocess.run(cmd3, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "1/1 evaluations done" in r.stdout
    reeval = json.load(open(run / "reeval" / "final.json"))
    own = json.load(open(run / "final.json"))
    assert "perturb" not in reeval or not reeval["perturb"]
    assert reeval["success_rate"] == own["success_rate"]
    assert reeval["mean_return"] == pytest.approx(own["mean_return"])
    assert len(reeval["successes_by_tried"]) == len(reeval["explored_histogram"])


@needs_build
def test_rounds_evaluates_every_saved_round(tmp_path):
    run = tmp_path / "coin_retry"
    train = [os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "retry",
             "--save-rounds", "--out", str(run), "--quiet"]
    subprocess.run(train, check=True, capture_output=True, timeout=120)
    cmd = [*SCRIPT, "--rounds", str(run), "--episodes", "4", "--jobs", "2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = open(run / "rounds_robust.csv").read().splitlines()
    labels = ["unchanged"] + [robustness.label(s) for s in robustness.PERTURBATIONS["coin"]]
    assert rows[0] == ",".join(["round", "val_success"] + labels)
    config = json.load(open(run / "config.json"))
    assert [int(x.split(",")[0]) for x in rows[1:]] == list(range(1, config["rounds"] + 1))
    best = json.load(open(run / "final.json"))["best_round"]
    unchanged = json.load(open(run / "rounds_robust" / f"round_{best:03d}" / "unchanged" / "final.json"))
    assert unchanged["episodes"] == 4 and unchanged["seed"] == config["eval_seed"]
    assert all(c != "" for c in rows[best].split(","))
    # Done evaluations are skipped; a folder without rounds/ is refused by name.
    again = subprocess.run(cmd + ["--plot", str(tmp_path / "rounds.png"), "--after-val", "0"],
                           capture_output=True, text=True, timeout=120)
    assert "0/0 evaluations done" in again.stdout
    # The summary over the rounds from the first to reach --after-val (0: all of them).
    summary = json.load(open(run / "rounds_summary.json"))
    unchanged_col = [float(x.split(",")[2]) for x in rows[1:]]
    assert summary["first_round"] == 1 and summary["rounds"] == config["rounds"]
    assert summary["mean"]["unchanged"] == pytest.approx(sum(unchanged_col) / len(unchanged_col))
    assert summary["min"]["unchanged"] == min(unchanged_col)
    assert summary["picked_round"] == best and summary["picked"]["unchanged"] == unchanged_col[best - 1]
    assert f"| {run.name} | 1 | {config['rounds']} |" in again.stdout
    # A bar no round reaches summarises nothing.
    never = subprocess.run(cmd + ["--after-val", "1"], capture_output=True, text=True, timeout=120)
    val = [float(x.split(",")[1]) for x in rows[1:]]
    summary = json.load(open(run / "rounds_summary.json"))
    if max(val) < 1:
        assert summary["first_round"] is None and summary["rounds"] == 0 and summary["mean"] == {}
    else:
        assert summary["first_round"] == 1 + val.index(1.0)
    assert never.returncode == 0
    # --from-round K starts the window at round K at the earliest.
    last = config["rounds"]
    tail = subprocess.run(cmd + ["--after-val", "0", "--from-round", str(last)], capture_output=True, text=True,
                          timeout=120)
    summary = json.load(open(run / "rounds_summary.json"))
    assert tail.returncode == 0 and summary["first_round"] == last and summary["rounds"] == 1
    assert summary["mean"]["unchanged"] == unchanged_col[-1]
    assert (tmp_path / "rounds.png").read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run([*SCRIPT, "--rounds", str(tmp_path)], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0 and "has no rounds/ folder" in bad.stderr
    bad = subprocess.run([*SCRIPT, "--rounds", str(run), "--after-val", "2"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0 and "--after-val must be in [0, 1]" in bad.stderr
