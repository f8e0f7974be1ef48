"""The package's readers of files the binaries write, fuzzed with Hypothesis from real files: any
mutation (bytes overwritten, inserted, the file cut short) gives either a value or the reader's
own clear error, never another exception. policy.bin (PolicyFileError), live.bin (LiveFileError,
and a writer caught mid-update), a run folder's damage check (words, never an exception),
TensorBoard event files (the events up to the first bad record) and the environment channel
(ChannelVersionError). HYPOTHESIS_PROFILE=long runs 20 times as many examples."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from conftest import BUILD, needs  # noqa: E402

from critiq_retry import live, policy, runs, tensorboard  # noqa: E402

for profile, examples in (("ci", 150), ("long", 3000)):
    settings.register_profile(profile, max_examples=examples, deadline=None,
                              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

pytestmark = needs("retry_train", "env_server")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished coin-small ReTRy run folder (and its TensorBoard export)."""
    out = tmp_path_factory.mktemp("fuzz") / "coin__retry__0"
    subprocess.run([os.path.join(BUILD, "retry_train"), "--preset", "coin-small", "--method", "retry",
                    "--out", str(out), "--quiet"], check=True, capture_output=True)
    tensorboard.export(str(out), str(out / "tensorboard"))
    return out


# A mutation: (position as a fraction of the length, replacement bytes) edits, an insertion and a cut.
edits = st.lists(st.tuples(st.floats(0, 1), st.binary(min_size=1, max_size=8)), max_size=6)
mutation = st.tuples(edits, st.none() | st.tuples(st.floats(0, 1), st.binary(min_size=1, max_size=16)),
                     st.none() | st.floats(0, 1))


def mutate(data, m):
    edits, insert, cut = m
    b = bytearray(data)
    for where, new in edits:
        at = int(where * max(len(b) - 1, 0))
        b[at:at + len(new)] = new
    if insert is not None:
        at = int(insert[0] * len(b))
        b[at:at] = insert[1]
    if cut is not None:
        del b[int(cut * len(b)):]
    return bytes(b)


def mutated_copy(src, dst, m):
    with open(src, "rb") as f:
        data = f.read()
    with open(dst, "wb") as f:
        f.write(mutate(data, m))


@given(m=mutation)
def test_policy_bin(run, tmp_path, m):
    path = tmp_path / "policy.bin"
    mutated_copy(run / "policy.bin", path, m)
    try:
        p = policy.Policy(str(path))
    except policy.PolicyFileError:
        return
    with np.errstate(all="ignore"):  # mutated weights may overflow: a value, not an error
        a = p.act(np.zeros(len(p.mean), np.float32))
    assert a.shape == (p.action_dim,)


@given(m=mutation)
def test_live_bin(run, tmp_path, m):
    folder = tmp_path / "live"
    folder.mkdir(exist_ok=True)
    mutated_copy(run / "live.bin", folder / "live.bin", m)
    try:
        r = live.read(str(folder), retries=3)
    except live.LiveFileError:
        return
    assert r.rows.ndim == 2 and r.rows.shape[1] == len(r.columns)
    assert r.state in ("running", "finished", "stopped", "failed", "died", "unknown")


@given(seq_odd=st.booleans(), counters=st.binary(min_size=64, max_size=64), extra_rows=st.integers(0, 1000),
       torn=st.binary(max_size=64))
def test_live_bin_caught_mid_write(run, tmp_path, seq_odd, counters, extra_rows, torn):
    """The writer killed or caught between its steps: the sequence odd, counters half written, the
    row count ahead of the rows or a row half there. The reader returns the whole rows it can map."""
    folder = tmp_path / "mid"
    folder.mkdir(exist_ok=True)
    data = bytearray((run / "live.bin").read_bytes())
    header = np.frombuffer(bytes(data[:live.HEADER.itemsize]), dtype=live.HEADER)[0]
    rows, ncol = int(header["rows"]), int(header["columns"])
    data[40:48] = (int(header["seq"]) | int(seq_odd)).to_bytes(8, "little")
    data[48:112] = counters
    data[32:40] = (rows + extra_rows).to_bytes(8, "little")
    end = live.HEADER_BYTES + rows * 8 * ncol
    data[end:end + len(torn)] = torn
    (folder / "live.bin").write_bytes(bytes(data))
    r = live.read(str(folder), retries=3)
    assert r.rows.shape[1] == ncol and rows <= len(r.rows) <= int(header["capacity"])
    assert np.array_equal(r.rows[:rows], live.read(str(run)).rows[:rows])


@given(name=st.sampled_from(["final.json", "metrics.csv", "config.json", "policy.bin"]), m=mutation)
def test_a_run_folders_damage_check(run, tmp_path, name, m):
    folder = tmp_path / "coin__retry__0"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(run, folder, ignore=shutil.ignore_patterns("tensorboard", "checkpoint.bin", "live.bin"))
    mutated_copy(run / name, folder / name, m)
    found = runs.damage(str(folder), policy.Policy)
    assert found is None or isinstance(found, str)
    if found is None and name != "policy.bin":  # a harmless edit: the file still parses
        if name.endswith(".json"):
            assert isinstance(json.loads((folder / name).read_text(encoding="utf-8")), dict)


@given(m=mutation)
def test_tensorboard_event_files(run, tmp_path, m):
    src = sorted((run / "tensorboard").iterdir())[0]
    path = tmp_path / "events"
    mutated_copy(src, path, m)
    events, good = tensorboard.read_events(str(path))
    assert 0 <= good <= os.path.getsize(path)
    whole, _ = tensorboard.read_events(str(src))
    assert len(events) <= len(whole) + 1  # an insertion may split nothing into more records


@pytest.fixture(scope="module")
def channel_file(tmp_path_factory):
    pytest.importorskip("gymnasium")
    from critiq_retry import envs
    server = envs.EnvServer("coin", num_envs=2)
    copy = tmp_path_factory.mktemp("channel") / "channel"
    shutil.copyfile(server.path, copy)
    server.close()
    return copy


@given(m=mutation)
def test_the_environment_channel(channel_file, tmp_path, m):
    from critiq_retry import envs
    path = tmp_path / "channel"
    mutated_copy(channel_file, path, m)
    try:
        c = envs.Channel(str(path))
    except envs.ChannelVersionError:
        return
    assert c.action.shape == (c.num_envs, c.action_dim) and c.snapshot.shape == (c.num_envs, c.snapshot_bytes)
    c.close()
