"""critiq-peers without the peers themselves: its test episodes are evaluate's (the same 100
episodes of the test seed give the same numbers), and its table puts a peer's seeds beside ours."""
import json
import os
import subprocess

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from conftest import BUILD, needs  # noqa: E402

from critiq_retry.peers import on_tasks  # noqa: E402


@needs("env_server", "evaluate")
def test_its_test_episodes_are_evaluates(tmp_path, monkeypatch):
    monkeypatch.setattr(on_tasks, "TEST_EPISODES", 20)
    ours = on_tasks.evaluate(lambda obs: np.zeros(4, np.float32), "drawer", BUILD)
    r = subprocess.run([os.path.join(BUILD, "evaluate"), "--task", "drawer", "--policy", "zero", "--episodes", "20",
                        "--seed", str(on_tasks.TEST_SEED), "--out", str(tmp_path)], capture_output=True, check=True)
    theirs = json.load(open(tmp_path / "final.json"))
    for key in ("success_rate", "mean_return", "mean_length", "exploration_level", "explored_histogram"):
        assert ours[key] == pytest.approx(theirs[key], rel=1e-12, abs=1e-12), key


def test_the_table_shows_a_peer_beside_our_method(tmp_path):
    peers, ours = tmp_path / "peers", tmp_path / "ours"
    for root, name, values in ((peers, "imitation-bc", [0.2, 0.4]), (ours, "bc", [0.3, 0.5, 0.4])):
        for seed, v in enumerate(values):
            folder = root / f"drawer__{name}__{seed}"
            folder.mkdir(parents=True)
            json.dump({"success_rate": v, "exploration_level": 1, "teacher_queries": 1000, "train_wall_time_s": 60,
                       "train_env_steps": 6000}, open(folder / "final.json", "w"))
    out = tmp_path / "peers.md"
    on_tasks.main(["table", "--root", str(peers), "--ours", str(ours), "--out", str(out)])
    rows = {line.split(" | ")[1]: line for line in out.read_text().splitlines() if line.startswith("| drawer")}
    assert "| 3 | 0.40 ±" in rows["bc"] and "0.30, 0.50, 0.40" in rows["bc"]
    assert "| 2 | 0.30 ±" in rows["imitation-bc"] and "| 1000 | 1.0 | 100 |" in rows["imitation-bc"]
    assert "| 0 | not run |" in rows["sb3-sac"]
