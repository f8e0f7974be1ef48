"""The orchestration contract on real runs: live.bin read while a run runs, .npy traces opened
with mmap_mode="r" that match the run's own numbers, the numpy policy reproducing the C++
actions, and torn live files read as "stopped at row k"."""
import csv
import json
import os
import shutil
import subprocess
import time

import numpy as np
import pytest
from conftest import BUILD, needs_build

from critiq_retry import live
from critiq_retry import policy



@needs_build
def test_live_file_grows_while_the_run_runs_and_ends_as_metrics_and_final(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "retry",
                             "--steps", "200000", "--rounds", "20", "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen_steps, seen_rows, t0 = [], [], time.time()
    while proc.poll() is None and time.time() - t0 < 120:
        r = live.read(str(out)) if (out / "live.bin").exists() else None
        if r is not None and r.state == "running":
            seen_steps.append(r.counters["env_steps"])
            seen_rows.append(len(r.rows))
        time.sleep(0.05)
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    # While it ran: the step counter rose between rows (per chunk, not per round), rows appeared.
    assert len(set(seen_steps)) > 20, seen_steps[:50]
    assert max(seen_rows) >= 2 and seen_rows == sorted(seen_rows)
    assert seen_steps == sorted(seen_steps)
    r = live.read(str(out))
    assert r.state == "finished" and len(r.rows) == 20
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert r.columns == list(rows[0].keys())
    for name in r.columns:  # the CSV prints rounded values; the live file holds them exactly
        assert r.rows[-1, r.columns.index(name)] == pytest.approx(float(rows[-1][name]), rel=1e-3, abs=1e-3), name
    final = json.load(open(out / "final.json"))
    assert r.counters["env_steps"] == final["train_env_steps"] == 200000
    assert r.counters["fraction"] == 1.0


@needs_build
def test_trace_npy_matches_the_evaluation_and_the_numpy_policy_matches_cpp(tmp_path):
    for binary, args in (("critiq_train", ["--task", "drawer", "--method", "bc", "--demos", "3", "--bc-steps", "50",
                                           "--val-episodes", "1", "--eval-episodes", "1"]),
                         ("retry_train", ["--task", "push", "--method", "sac", "--steps", "1500", "--rounds", "1",
                                          "--warmup", "500", "--val-episodes", "1", "--eval-episodes", "1"]),
                         # A learned teacher's: it reads the teacher's view, and so does the numpy reader.
                         ("retry_train", ["--task", "coin", "--method", "sac", "--view", "teacher", "--hindsight",
                                          "--steps", "1500", "--rounds", "1", "--warmup", "500", "--val-episodes", "1",
                                          "--eval-episodes", "1"]),
                         # A GRU student without flags: its state goes on through each episode.
                         ("critiq_train", ["--task", "drawer", "--method", "bc", "--memory", "gru", "--gru-hidden", "16",
                                           "--demos", "3", "--bc-steps", "20", "--val-episodes", "1",
                                           "--eval-episodes", "1"]),
                         # SAC's recurrent actor: a tanh-Gaussian head on the GRU's state.
                         ("retry_train", ["--task", "push", "--method", "sac", "--memory", "gru", "--gru-hidden", "16",
                                          "--steps", "1500", "--rounds", "1", "--warmup", "500", "--val-episodes", "1",
                                          "--eval-episodes", "1"])):
        view = "teacher" if "--view" in args else "student"
        binary = binary if view == "student" else "retry_train_teacher"
        binary = binary if "--memory" not in args else binary + "_gru"
        run = tmp_path / binary
        cmd = [os.path.join(BUILD, binary.removesuffix("_teacher").removesuffix("_gru")), *args, "--out", str(run),
               "--quiet"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        trace, ev = tmp_path / f"{binary}_trace", tmp_path / f"{binary}_eval"
        subprocess.run([os.path.join(BUILD, "evaluate"), "--policy", str(run / "policy.bin"), "--episodes", "4",
                        "--seed", "9", "--trace", str(trace), "--trace-episodes", "4", "--out", str(ev), "--quiet"],
                       check=True, stdout=subprocess.DEVNULL)
        final = json.load(open(ev / "final.json"))
        arr = {f[:-4]: np.load(trace / f, mmap_mode="r") for f in os.listdir(trace)}
        assert isinstance(arr["action"], np.memmap)
        n = len(arr["episode"])
        assert n == final["env_steps"] == round(final["mean_length"] * 4)
        assert arr["success"].sum() == round(final["success_rate"] * 4)
        assert arr["reward"].sum() == pytest.approx(final["mean_return"] * 4, rel=1e-9)
        assert arr["student_obs"].shape[0] == arr["teacher_obs"].shape[0] == arr["action"].shape[0] == n
        assert list(np.unique(arr["episode"])) == [0, 1, 2, 3]
        # The numpy forward pass reproduces the C++ actions on the observations they were taken at.
        p = policy.Policy(str(run / "policy.bin"))
        assert p.view == view
        if binary.endswith("_gru"):
            assert p.memory == "gru" and arr["student_obs"].shape[1] == len(p.mean) == arr["teacher_obs"].shape[1] - 3
            acts = p.act(arr["student_obs"], arr["episode"])
            # The state matters: fed as one episode, the later episodes' actions differ.
            assert np.abs(p.act(arr["student_obs"]) - arr["action"]).max() > 1e-3
        else:
            acts = p.act(arr[f"{view}_obs"])
        assert np.abs(acts - arr["action"]).max() < 1e-6, binary


def test_torn_and_truncated_live_files(tmp_path):
    if not os.path.exists(os.path.join(BUILD, "retry_train")):
        pytest.skip("build/ not built")
    run = tmp_path / "run"
    subprocess.run([os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "sac", "--out",
                    str(run), "--quiet"], check=True, stdout=subprocess.DEVNULL)
    full = live.read(str(run))
    assert len(full.rows) == 3
    cols = len(full.columns)
    for keep, rows in ((4096 + 8 * cols * 2 + 17, 2), (4096 + 5, 0)):  # killed mid-row: complete rows only
        d = tmp_path / f"torn{keep}"
        d.mkdir()
        with open(run / "live.bin", "rb") as f:
            (d / "live.bin").write_bytes(f.read()[:keep])
        r = live.read(str(d))
        assert len(r.rows) == rows
        np.testing.assert_array_equal(r.rows, full.rows[:rows])
    short = tmp_path / "short"
    short.mkdir()
    (short / "live.bin").write_bytes(b"CRQLIVE\x00" + b"\x00" * 100)
    with pytest.raises(live.LiveFileError, match="shorter than its header"):
        live.read(str(short))
    bad = tmp_path / "bad"
    shutil.copytree(run, bad)
    with open(bad / "live.bin", "r+b") as f:
        f.write(b"NOTALIVE")
    with pytest.raises(live.LiveFileError, match="not a live file"):
        live.read(str(bad))
    with pytest.raises(policy.PolicyFileError, match="not a policy file"):
        policy.Policy(str(bad / "live.bin"))
