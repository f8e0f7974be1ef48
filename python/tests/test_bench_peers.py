"""bench_peers.py: our bench_sac and a peer script side by side, the ratio of the two rates."""
import json
import subprocess
import sys

import pytest
from conftest import BUILD, needs

SCRIPT = [sys.executable, "-m", "critiq_retry.bench_peers"]


@needs("bench_sac")
def test_prints_both_rates_and_their_ratio(tmp_path):
    fake = tmp_path / "peer.py"
    # A stand-in peer with a known rate that checks it got the steps and width it was asked for.
    fake.write_text("import json, os, sys\n"
                    "assert sys.argv[1:] == ['300', '16'], sys.argv\n"
                    "assert os.environ['OPENBLAS_NUM_THREADS'] == '1'\n"
                    "print(json.dumps({'env_steps_per_s': 100.0, 'eval_return': -1.5}))\n")
    r = subprocess.run([*SCRIPT, "--steps", "300", "--warmup", "100", "--hidden", "16",
                        "--repeats", "2", "--peer", str(fake)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    assert len(out["repeats"]) == 2
    for rep in out["repeats"]:
        assert rep["peer"]["env_steps_per_s"] == 100.0
        assert rep["ours"]["env_steps_per_s"] > 0
        assert rep["ratio"] == pytest.approx(rep["ours"]["env_steps_per_s"] / 100.0)
    assert "| median |" in r.stdout


def test_bad_input_is_one_line_and_nonzero(tmp_path):
    r = subprocess.run([*SCRIPT, "--peer", str(tmp_path / "missing.py"), "--build", BUILD],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "no peer script" in r.stderr or "no bench_sac" in r.stderr
    r = subprocess.run([*SCRIPT, "--warmup", "30000"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--warmup" in r.stderr


@needs("bench_sac")
def test_native_runs_rltools_own_benchmark_beside_bench_sac_at_its_shapes(monkeypatch, capsys):
    """--native: bench_sac at RLtools' benchmark shapes (10,000 steps, 100 warm-up, batch 100,
    64 wide) and the native benchmark, alternating which runs first; the ratio of the medians."""
    from critiq_retry import bench_peers
    from critiq_retry.peers import rltools_native
    calls = []
    monkeypatch.setattr(rltools_native, "build", lambda cache: ("/bin/true", "a" * 40, "g++ 12"))
    monkeypatch.setattr(rltools_native, "run", lambda binary: calls.append("peer") or {"env_steps_per_s": 1000.0})
    monkeypatch.setattr(bench_peers, "ours", lambda build, steps, warmup, hidden, batch=256: calls.append(
        ("ours", steps, warmup, hidden, batch)) or {"env_steps_per_s": 2500.0, "return": -150.0})
    assert bench_peers.main(["--native", "--repeats", "3", "--build", BUILD]) == 0
    shapes = ("ours", 10000, 100, 64, 100)
    assert calls == [shapes, "peer", "peer", shapes, shapes, "peer"]
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert out["bench"] == "sac_vs_rltools_native" and out["ratio"] == 2.5 and out["batch"] == 100


@needs("bench_mlp")
def test_gru_runs_bench_mlp_beside_torchs_gru_on_the_same_shapes(tmp_path):
    """--gru: bench_mlp --gru and peers/torch_gru.py (under --torch-python) with the same shape
    flags, one thread each; the ratios of the two rates. A stand-in Python checks what it got."""
    fake = tmp_path / "python"
    fake.write_text("#!/usr/bin/env bash\n"
                    "[[ \"$1\" == */peers/torch_gru.py ]] || exit 3\n"
                    "shift\n"
                    "[ \"$*\" = '--gru 4,8 --seq-len 3 --gru-batch 2 --seconds 0.01' ] || exit 4\n"
                    "[ \"$OMP_NUM_THREADS\" = 1 ] || exit 5\n"
                    "echo '{\"net\": \"torch gru 4-8\", \"train_steps_per_s\": 100.0, \"infer_calls_per_s\": 1000.0}'\n")
    fake.chmod(0o755)
    r = subprocess.run([*SCRIPT, "--gru", "4,8", "--seq-len", "3", "--gru-batch", "2", "--seconds", "0.01",
                        "--repeats", "2", "--torch-python", str(fake), "--build", BUILD],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    assert out["bench"] == "gru_vs_torch" and len(out["repeats"]) == 2
    for rep in out["repeats"]:
        assert rep["ours"]["net"] == "gru 4-8" and rep["ours"]["params"] == 3 * 8 * (4 + 8 + 2)
    ours = sorted(rep["ours"]["train_steps_per_s"] / 100.0 for rep in out["repeats"])
    assert out["train_ratio"] == pytest.approx(sum(ours) / 2)
    r = subprocess.run([*SCRIPT, "--gru", "4", "--build", BUILD], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--gru '4' must be INPUT,HIDDEN" in r.stderr
