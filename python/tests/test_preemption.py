"""SIGTERM at random moments: retry_train and critiq_train are each stopped 10 times and resumed as
the experiment runner would (runs.launch_command: --resume from a checkpoint, else a fresh
start). Every stop leaves a readable folder (config.json, whole metrics.csv rows, live.bin), and
the final numbers equal an uninterrupted run's."""
import csv
import json
import os
import random
import signal
import subprocess
import time

import pytest
from conftest import BUILD, needs_build

from critiq_retry import live, runs
from critiq_retry.compare_runs import timed

pytestmark = needs_build

RUNS = {
    "retry_train": ["--preset", "coin-small", "--method", "retry", "--steps", "300000", "--rounds", "5",
                    "--eval-episodes", "10"],
    "critiq_train": ["--preset", "coin-small", "--method", "critiq", "--iterations", "32", "--eval-episodes", "10"],
}
# From start to SIGTERM: 0.2 or 0.3 s (the stop handlers are in place by then) plus a random
# share of the uninterrupted run's wall time, so that the ten stops land before the run could
# end on a faster machine too (in seconds they ended it after six stops on one 2.3 times faster
# than the one these shares were tuned on). ReTRy keeps every chunk (its checkpoint is the
# moment it stopped); imitation goes back to its last iteration (a 17th of the run), so it
# needs longer to get anywhere. The 0.2 s are fixed, so a fast build makes them a larger share of
# the run: retry_train's 150,000 steps took 2.6 s with the AVX-512 kernels and ended after nine
# stops, hence 300,000.
DELAY = {"retry_train": (0.2, 0.04), "critiq_train": (0.3, 0.12)}
STOPS = 10


def command(binary, folder):
    return [os.path.join(BUILD, binary)] + RUNS[binary] + ["--out", folder, "--quiet", "--threads", "1"]


def numbers(folder):
    """final.json, policy.bin and metrics.csv without their wall-clock fields."""
    final = {k: v for k, v in json.load(open(os.path.join(folder, "final.json"))).items() if not timed(k)}
    rows = list(csv.reader(open(os.path.join(folder, "metrics.csv"))))
    keep = [i for i, c in enumerate(rows[0]) if not timed(c)]
    return final, open(os.path.join(folder, "policy.bin"), "rb").read(), [[r[i] for i in keep] for r in rows]


def assert_readable(folder):
    json.load(open(os.path.join(folder, "config.json")))
    rows = list(csv.reader(open(os.path.join(folder, "metrics.csv"))))
    assert rows and all(len(r) == len(rows[0]) for r in rows), rows
    if os.path.exists(os.path.join(folder, "live.bin")):
        assert live.read(folder).state in ("stopped", "finished", "failed")


@pytest.mark.parametrize("binary", sorted(RUNS))
def test_sigterm_at_random_moments_then_resume_gives_the_same_numbers(binary, tmp_path):
    full, cut = str(tmp_path / "full"), str(tmp_path / "cut")
    t0 = time.time()
    subprocess.run(command(binary, full), check=True, capture_output=True, timeout=600)
    run_s = time.time() - t0
    rng = random.Random(binary)
    stops, resumed, attempts = 0, 0, 0
    while not os.path.exists(os.path.join(cut, "final.json")):
        attempts += 1
        assert attempts < 40, f"{binary}: no end after {attempts} starts"
        os.makedirs(cut, exist_ok=True)
        cmd = runs.launch_command(cut, command(binary, cut))
        resumed += "--resume" in cmd
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if stops < STOPS:
            base, share = DELAY[binary]
            time.sleep(base + rng.uniform(0.1, 1.0) * share * run_s)
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=600)
        if proc.returncode == runs.STOPPED:
            stops += 1
            assert "stopped by signal 15" in out, out
            assert_readable(cut)
        else:
            assert proc.returncode == 0, err  # it ended before the signal came
    assert stops == STOPS, f"{binary}: only {stops} stops before it finished (the whole run: {run_s:.1f} s)"
    assert resumed >= 3, f"{binary}: {resumed} of {attempts} starts resumed a checkpoint"
    a, b = numbers(cut), numbers(full)
    assert a[0] == b[0]
    assert a[1] == b[1]
    assert a[2] == b[2]
    assert not os.path.exists(os.path.join(cut, "checkpoint.bin"))
