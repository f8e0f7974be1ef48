"""The Gymnasium adapter (critiq_retry.envs) over build/env_server: Gymnasium's own checker, the
same episodes as `evaluate --trace` bit for bit, seeding, snapshots, the vector env, and the
errors: bad actions, a dead server, a client that goes, another layout version."""
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from conftest import BUILD, needs  # noqa: E402

from critiq_retry import envs  # noqa: E402

pytestmark = needs("env_server", "evaluate")


@pytest.fixture
def drawer():
    env = envs.SearchEnv("drawer")
    yield env
    env.close()


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie child counts as gone.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_gymnasiums_checker_passes(drawer):
    from gymnasium.utils.env_checker import check_env
    check_env(drawer, skip_render_check=True)


def test_ids_are_registered_with_options_as_a_keyword():
    env = gym.make("critiq/NavigationSearch-v0", options=5)
    try:
        obs, info = env.reset(seed=3)
        assert env.unwrapped.num_options == 5 and info["tried"].shape == (5,)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    for name in envs.TASK_IDS.values():
        assert f"critiq/{name}-v0" in gym.envs.registry


@pytest.mark.parametrize("task,policy", [("drawer", "teacher"), ("nav", "random"), ("push", "teacher")])
def test_an_episode_equals_evaluates_trace_bit_for_bit(tmp_path, task, policy):
    trace = tmp_path / "trace"
    subprocess.run([os.path.join(BUILD, "evaluate"), "--task", task, "--policy", policy, "--episodes", "2",
                    "--seed", "777", "--trace", str(trace), "--trace-episodes", "2"],
                   check=True, capture_output=True)
    t = {name[:-4]: np.load(trace / name) for name in os.listdir(trace)}
    env = envs.SearchEnv(task, horizon="eval")
    try:
        for ep in range(2):
            rows = np.flatnonzero(t["episode"] == ep)
            obs, info = env.reset(seed=777) if ep == 0 else env.reset()
            assert info["context"] == t["context"][rows[0]]
            for k in rows:
                assert obs.tobytes() == t["student_obs"][k].tobytes()
                assert info["teacher_obs"].tobytes() == t["teacher_obs"][k].tobytes()
                obs, reward, terminated, truncated, info = env.step(t["action"][k])
                assert reward == t["reward"][k]
                assert info["success"] == bool(t["success"][k]) and info["failure"] == bool(t["failure"][k])
                assert info["tried"].sum() == t["tried"][k] and info["steps"] == t["step"][k] + 1
            assert terminated or truncated  # the trace's episode ended where ours did
    finally:
        env.close()


def test_seeds_repeat_and_episodes_follow_on(drawer):
    first, _ = drawer.reset(seed=5)
    second, _ = drawer.reset()
    again, _ = drawer.reset(seed=5)
    assert first.tobytes() == again.tobytes() and first.tobytes() != second.tobytes()
    _, info = drawer.reset(seed=5, options={"context": 2})
    assert info["context"] == 2
    a, _ = drawer.reset(options={"episode_seed": 99})
    b, _ = drawer.reset(options={"episode_seed": 99})
    assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="context must be in 0..2"):
        drawer.reset(options={"context": 3})
    with pytest.raises(ValueError, match="unknown reset options"):
        drawer.reset(options={"goal": 1})


def test_the_expert_solves_and_snapshots_restore_bit_for_bit(drawer):
    drawer.reset(seed=11)
    for _ in range(15):
        drawer.step(drawer.expert_action())
    snap = drawer.save()
    trail = [drawer.step(drawer.expert_action())[0].tobytes() for _ in range(10)]
    obs, info = drawer.restore(snap)
    assert info["steps"] == 15
    assert [drawer.step(drawer.expert_action())[0].tobytes() for _ in range(10)] == trail
    while True:
        _, _, terminated, truncated, info = drawer.step(drawer.expert_action())
        if terminated or truncated:
            break
    assert info["success"]
    with pytest.raises(RuntimeError, match="call reset"):
        drawer.step(drawer.action_space.sample())
    drawer.restore(snap)  # a restored state steps again
    drawer.step(drawer.expert_action())
    with pytest.raises(ValueError, match="bytes"):
        drawer.restore(snap[:-1])
    with pytest.raises(envs.EnvServerError, match="not a snapshot of this server"):
        drawer.restore(bytes(len(snap)))


def test_bad_actions_are_refused_and_the_server_is_unharmed(drawer):
    drawer.reset(seed=1)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        drawer.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="finite"):
        drawer.step(np.array([0, np.nan, 0, 0], np.float32))
    # The server's own check, for clients that write the file themselves.
    c = drawer._c
    c.action[0] = [0, np.inf, 0, 0]
    with pytest.raises(envs.EnvServerError, match=r"env 0: action\[1\] is infinite"):
        c.call(envs.STEP)
    _, _, _, _, info = drawer.step(np.zeros(4, np.float32))
    assert info["steps"] == 1


def test_a_dead_server_raises_a_clear_error():
    env = envs.SearchEnv("coin")
    path = env.server.path
    env.reset(seed=0)
    os.kill(env.server.proc.pid, signal.SIGKILL)
    env.server.proc.wait()
    with pytest.raises(envs.EnvServerDied, match="exited with code -9"):
        env.step(env.action_space.sample())
    env.close()  # its file goes too
    assert not os.path.exists(path)


def test_close_ends_the_server_and_removes_its_file():
    env = envs.SearchEnv("coin")
    proc, path = env.server.proc, env.server.path
    assert os.path.exists(path)
    env.close()
    env.close()
    assert proc.returncode == 0 and not os.path.exists(path)


def test_the_server_exits_when_its_client_goes(tmp_path):
    script = ("import os, sys; from critiq_retry import envs; e = envs.SearchEnv('coin'); "
              "print(e.server.proc.pid, e.server.path, flush=True); os.kill(os.getpid(), 9)")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True).stdout.split()
    pid, path = int(out[0]), out[1]
    deadline = time.monotonic() + 5
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not alive(pid) and not os.path.exists(path)


def test_a_server_that_cannot_start_says_why():
    with pytest.raises(envs.EnvServerError, match="number of options must be in"):
        envs.SearchEnv("drawer", options=99)
    with pytest.raises(ValueError, match="horizon"):
        envs.SearchEnv("drawer", horizon="long")


def test_another_layout_version_is_refused(drawer, tmp_path):
    copy = tmp_path / "channel"
    shutil.copyfile(drawer.server.path, copy)
    with open(copy, "r+b") as f:
        f.seek(8)
        f.write((2).to_bytes(4, "little"))
    with pytest.raises(envs.ChannelVersionError, match="layout version 2, this client reads version 1"):
        envs.Channel(str(copy))
    with open(copy, "r+b") as f:
        f.write(b"NOTCHANL")
    with pytest.raises(envs.ChannelVersionError, match="not an environment channel"):
        envs.Channel(str(copy))


@pytest.mark.skipif(not hasattr(gym.vector, "AutoresetMode"), reason="the vector env follows Gymnasium 1.x")
def test_the_vector_env_equals_single_envs_at_any_thread_count():
    runs = {}
    actions = np.random.default_rng(0).uniform(-1, 1, (120, 4, 4)).astype(np.float32)
    for threads in (1, 2):
        v = envs.SearchVectorEnv("drawer", num_envs=4, threads=threads)
        obs, _ = v.reset(seed=40)
        trail = [obs.copy()]
        for a in actions:
            obs, reward, terminated, truncated, info = v.step(a)
            trail.append(obs.copy())
        v.close()
        runs[threads] = np.stack(trail)
    assert runs[1].tobytes() == runs[2].tobytes()
    # Env 2 of the vector is a single env seeded 40 + 2, up to its first episode's end.
    single = envs.SearchEnv("drawer")
    obs, _ = single.reset(seed=42)
    for t, a in enumerate(actions):
        assert obs.tobytes() == runs[1][t, 2].tobytes()
        obs, _, terminated, truncated, _ = single.step(a[2])
        if terminated or truncated:
            break
    single.close()


@pytest.mark.skipif(not hasattr(gym.vector, "AutoresetMode"), reason="the vector env follows Gymnasium 1.x")
def test_the_vector_env_resets_an_ended_episode_on_the_next_step():
    v = envs.SearchVectorEnv("coin", num_envs=2, threads=1, horizon=3)
    try:
        v.reset(seed=0)
        zero = np.zeros((2, v.single_action_space.shape[0]), np.float32)
        for _ in range(3):
            _, _, terminated, truncated, info = v.step(zero)
        assert truncated.all() and (info["steps"] == 3).all()
        _, reward, terminated, truncated, info = v.step(zero)
        assert (info["steps"] == 0).all() and not (terminated | truncated).any() and (reward == 0).all()
    finally:
        v.close()
