"""robustness.py on a real trained policy: one evaluation per perturbation, skipped once done."""
import json
import os
import subprocess
import sys

import pytest
from conftest import BUILD, ROOT

import robustness

SCRIPT = os.path.join(ROOT, "python", "analysis", "robustness.py")
needs_build = pytest.mark.skipif(not os.path.exists(os.path.join(BUILD, "critiq_train")),
                                 reason="build/critiq_train not built")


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
    cmd = [sys.executable, SCRIPT, str(tmp_path), "--episodes", "5", "--jobs", "2"]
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
    cmd3 = [sys.executable, SCRIPT, str(tmp_path), "--episodes", "3", "--reeval-only"]
    r = subprocess.run(cmd3, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "1/1 evaluations done" in r.stdout
    reeval = json.load(open(run / "reeval" / "final.json"))
    own = json.load(open(run / "final.json"))
    assert "perturb" not in reeval or not reeval["perturb"]
    assert reeval["success_rate"] == own["success_rate"]
    assert reeval["mean_return"] == pytest.approx(own["mean_return"])
    assert len(reeval["successes_by_tried"]) == len(reeval["explored_histogram"])
