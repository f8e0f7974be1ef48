"""critiq-tensorboard on real runs: it follows a running run's live.bin into event files that
TensorBoard's own reader reads back, with the validation curve of metrics.csv; exporting again
adds nothing, and a run redone in the same folder is written anew."""
import csv
import os
import subprocess
import sys

import pytest
from conftest import BUILD, needs_build

from critiq_retry import tensorboard as tb

EXPORT = [sys.executable, "-m", "critiq_retry.tensorboard"]


def accumulator(folder):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(folder))
    ea.Reload()
    return ea


def column(run, name):
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return [float(r["env_steps"]) for r in rows], [float(r[name]) for r in rows]


def points(folder):
    """Every scalar point of the folder's event files, by TensorBoard's reader."""
    ea = accumulator(folder)
    return sum(len(ea.Scalars(t)) for t in ea.Tags()["scalars"])


def test_crc32c_and_records():
    assert tb.crc32c(b"123456789") == 0xE3069283  # the CRC-32C check value
    data = tb.event(1.5, 7, [("a/b", 0.25)])
    assert tb.decode_event(data) == (1.5, 7, [("a/b", 0.25)])
    assert len(tb.record(data)) == 8 + 4 + len(data) + 4


@needs_build
def test_follows_a_running_run_into_tensorboard_event_files(tmp_path):
    run, logdir = tmp_path / "coin__retry__0", tmp_path / "tb"
    train = subprocess.Popen([os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "retry",
                              "--steps", "200000", "--rounds", "20", "--out", str(run), "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # Started beside the run (before its folder exists): follows it to its end, then exits.
    follow = subprocess.run([*EXPORT, str(run), "--logdir", str(logdir), "--follow", "--interval", "0.2"],
                            capture_output=True, text=True, timeout=300)
    assert train.wait(timeout=300) == 0, train.stderr.read()
    assert follow.returncode == 0, follow.stderr
    out = logdir / run.name
    ea = accumulator(out)
    steps, val = column(run, "eval/val_success")
    assert len(steps) == 20
    curve = ea.Scalars("eval/val_success")
    assert [e.step for e in curve] == steps
    assert [e.value for e in curve] == pytest.approx(val, abs=1e-4)
    # Exported while it ran: the live counters at several step counts, rising, each once.
    live_steps = [e.step for e in ea.Scalars("live/env_steps")]
    assert len(live_steps) > 3 and live_steps == sorted(set(live_steps)) and live_steps[-1] == 200000
    assert [e.value for e in ea.Scalars("live/env_steps")] == live_steps
    assert ea.Scalars("test/success_rate")[0].step == 200000
    # Again: nothing new, no point twice.
    before = points(out)
    again = subprocess.run([*EXPORT, str(run), "--logdir", str(logdir)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0, again.stderr
    assert "0 new points" in again.stdout
    assert points(out) == before
    assert len(tb.event_files(out)) == 1


@needs_build
def test_a_run_redone_in_its_folder_is_written_anew(tmp_path):
    run = tmp_path / "run"

    def train(seed):
        subprocess.run([os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "retry", "--seed",
                        str(seed), "--out", str(run), "--quiet", "--overwrite"], check=True, stdout=subprocess.DEVNULL)
        r = subprocess.run([*EXPORT, str(tmp_path)], capture_output=True, text=True, timeout=60)  # a sweep folder
        assert r.returncode == 0, r.stderr
        return accumulator(run / "tensorboard")

    first = train(1)
    assert len(first.Scalars("eval/val_return")) == 3
    ea = train(2)
    steps, ret = column(run, "loss/critic")
    curve = ea.Scalars("loss/critic")
    assert [e.step for e in curve] == steps
    assert [e.value for e in curve] == pytest.approx(ret, rel=1e-4, abs=1e-5)
    assert [e.value for e in curve] != pytest.approx([e.value for e in first.Scalars("loss/critic")])
    assert len(tb.event_files(run / "tensorboard")) == 1


def test_a_folder_without_runs_is_refused(tmp_path):
    r = subprocess.run([*EXPORT, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no run" in r.stderr
