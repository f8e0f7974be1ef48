"""--backend ray on a real local Ray cluster (`ray start --head`, not a mock): a small experiment in
which one run's Ray worker is killed mid-way (Ray retries the task; the trainer, told by
PR_SET_PDEATHSIG with SIGUSR1, wrote a checkpoint and the retried task resumes from it) and another run's
trainer is killed outright, ends with the numbers of the same experiment on the local backend."""
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

from conftest import SWEEP, needs_build

from critiq_retry import runs

# Ray's command line, installed beside this interpreter by pip (PATH may not have it yet).
RAY = os.path.join(os.path.dirname(sys.executable), "ray")
pytestmark = needs_build

SMALL = """
name = "small"
tasks = ["coin"]
methods = ["critiq", "retry"]
seeds = [0]
threads = 1
jobs = 2
report = "{tmp}/report.md"
figures = "{tmp}/figures"
[flags]
critiq = "--preset coin-small --eval-episodes 10"
retry = "--preset coin-small --steps 100000 --rounds 10 --eval-episodes 10"  # ROUNDS: rounds to spare after the kill at round 1
"""


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes(needle):
    """(pid, parent pid) of the trainers whose command line contains `needle`."""
    out = []
    for pid, cmd in runs.processes(needle).items():
        if "retry_train" not in cmd and "critiq_train" not in cmd:
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                out.append((pid, int(f.read().rsplit(")", 1)[1].split()[1])))
        except OSError:
            continue
    return out


ROUNDS = 10


def rows(folder):
    """The rounds metrics.csv holds (0 before the file exists)."""
    try:
        with open(os.path.join(folder, "metrics.csv")) as f:
            return max(0, len(f.readlines()) - 1)
    except OSError:
        return 0


def wait_gone(pid, timeout_s=30):
    """Until `pid` has exited (a zombie counts as gone: its children are reparented by then)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X"):
                    return
        except OSError:
            return
        time.sleep(0.01)


def watch_exit(pid, folder, timeout_s=20):
    """How a trainer told to stop ended: how long it took, and whether its checkpoint was there."""
    t0 = time.time()
    wait_gone(pid, timeout_s)
    return (f"trainer {pid} gone {time.time() - t0:.2f} s after SIGCONT; "
            f"checkpoint.bin {'present' if os.path.exists(os.path.join(folder, 'checkpoint.bin')) else 'absent'}")


def without_times(folder):
    final = json.load(open(os.path.join(folder, "final.json")))
    for k in ("wall_time_s", "train_wall_time_s", "train_steps_per_s"):
        final.pop(k, None)
    rows = [line.split(",") for line in open(os.path.join(folder, "metrics.csv")).read().splitlines()]
    keep = [i for i, c in enumerate(rows[0]) if not c.startswith("time/") and c != "wall_time_s"]
    metrics = [[r[i] for i in keep] for r in rows]
    return final, open(os.path.join(folder, "policy.bin"), "rb").read(), metrics


def test_ray_backend_survives_killed_worker_and_trainer(tmp_path):
    exp = tmp_path / "small.toml"
    exp.write_text(SMALL.format(tmp=tmp_path))
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    r = subprocess.run([*SWEEP, str(exp), "--out", str(local), "--runs-only"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr

    port = free_port()
    ray_tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths are limited
    token = os.path.join(ray_tmp, "auth_token")  # the cluster's token (README: one file on every node)
    with open(token, "w") as f:
        f.write(secrets.token_hex(32) + "\n")
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN_PATH=token)
    subprocess.run([RAY, "start", "--head", f"--port={port}", "--num-cpus=2", f"--temp-dir={ray_tmp}",
                    "--include-dashboard=false", "--disable-usage-stats"],
                   check=True, capture_output=True, env=env, timeout=120)
    try:
        sweep = subprocess.Popen([*SWEEP, str(exp), "--out", str(on_ray), "--runs-only",
                                  "--backend", "ray", "--address", f"127.0.0.1:{port}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        retry_dir, critiq_dir = str(on_ray / "coin__retry__0"), str(on_ray / "coin__critiq__0")
        killed_worker = killed_trainer = late = False
        seen = []  # what the kills met, for the failure messages
        deadline = time.time() + 300
        while sweep.poll() is None and time.time() < deadline and not (killed_worker and killed_trainer):
            if not killed_trainer:
                for pid, _ in processes(critiq_dir):  # the trainer itself, as soon as it runs
                    os.kill(pid, signal.SIGKILL)
                    killed_trainer = True
            if not killed_worker and not late and rows(retry_dir) >= 1:
                # Its first round done: kill the Ray worker running it (the trainer's parent). The
                # trainer is held (SIGSTOP) from before the check that it has rounds left until its
                # worker is dead, so that a loaded machine cannot let it finish in between; its
                # SIGUSR1 (PR_SET_PDEATHSIG) waits for SIGCONT.
                for trainer, worker in processes(retry_dir):
                    os.kill(trainer, signal.SIGSTOP)
                    done = rows(retry_dir)
                    if done < ROUNDS - 1:
                        os.kill(worker, signal.SIGKILL)
                        killed_worker = True
                        seen.append(f"trainer {trainer} held after round {done} of {ROUNDS}; worker {worker} killed")
                        wait_gone(worker)
                    else:
                        seen.append(f"trainer {trainer} was at round {done} of {ROUNDS} when first seen: too late")
                        late = True
                    os.kill(trainer, signal.SIGCONT)
                    if killed_worker:
                        seen.append(watch_exit(trainer, retry_dir))
            time.sleep(0.05)
        out, err = sweep.communicate(timeout=600)
        assert killed_worker and killed_trainer, "\n".join(seen) + "\n" + err
        assert sweep.returncode == 0, err
    finally:
        # Stops every Ray process of this machine: do not run this test beside a cluster of yours.
        subprocess.run([RAY, "stop", "--force"], capture_output=True, env=env, timeout=120)
        shutil.rmtree(ray_tmp, ignore_errors=True)

    for name in ("coin__critiq__0", "coin__retry__0"):
        a, b = without_times(local / name), without_times(on_ray / name)
        assert a[0] == b[0], name
        assert a[1] == b[1], name
        assert a[2] == b[2], name
    assert not os.path.exists(os.path.join(retry_dir, "checkpoint.bin"))
    log = open(os.path.join(retry_dir, "log.txt")).read()
    assert "--resume" in log, "\n".join(seen) + "\n" + log  # the retried task continued from the dying trainer's checkpoint
    assert log.count("$ ") >= 2, log
