"""label_conflicts.py: aliased features with agreeing labels are not conflicts, with disagreeing
ones they are; and it reads a real run folder's dataset."""
import json
import os
import subprocess

import numpy as np
import pytest
from conftest import BUILD, needs

from critiq_retry import label_conflicts


def test_conflicts_are_aliased_pairs_whose_teacher_actions_differ():
    rng = np.random.default_rng(1)
    feat = rng.normal(size=(200, 3)).astype(np.float32)
    obs = np.concatenate([np.vstack([feat, feat]), np.repeat([[0, 0], [1, 0]], 200, axis=0)], axis=1)
    same = np.vstack([feat[:, :2], feat[:, :2]])  # the flags change nothing the teacher does
    a, c, gap = label_conflicts.conflicts(obs, same, 2, samples=400)
    assert a == 1.0 and c == 0.0 and gap == pytest.approx(0.0)
    flipped = np.vstack([feat[:, :2] * 0 + 1, feat[:, :2] * 0 - 1])  # the flags decide the action
    a, c, gap = label_conflicts.conflicts(obs, flipped, 2, samples=400)
    assert a == 1.0 and c == 1.0 and gap == pytest.approx(np.sqrt(8), rel=1e-5)
    apart = obs.copy()
    apart[200:, :3] += 100.0  # features that tell the two groups apart: nothing aliased
    assert label_conflicts.conflicts(apart, flipped, 2, samples=400)[:2] == (0.0, 0.0)


@needs("critiq_train")
def test_reads_a_flag_students_run_and_refuses_one_without_flags(tmp_path, capsys):
    run = tmp_path / "dagger"
    subprocess.run([os.path.join(BUILD, "critiq_train"), "--preset", "coin-small", "--method", "dagger",
                    "--iterations", "1", "--out", str(run), "--quiet"], check=True, capture_output=True)
    label_conflicts.main([str(run), "--samples", "200"])
    row = capsys.readouterr().out.splitlines()[-1].split("|")
    assert row[1].strip() == "dagger" and row[2].strip() == "coin"
    assert 0.0 <= float(row[4]) <= 1.0 and 0.0 <= float(row[5]) <= float(row[4])
    cfg = json.loads((run / "config.json").read_text())
    cfg["memory"] = "gru"
    (run / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(SystemExit, match="no flags"):
        label_conflicts.main([str(run)])
