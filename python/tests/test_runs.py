"""runs.py: run folder names, and the preset facts read from the binaries (once per build
folder), which say which presets are head starts and which of them take --init-policy."""
import os
import stat

import pytest
from conftest import BUILD, needs_build

from critiq_retry import experiment, runs


def test_run_names_round_trip():
    assert runs.run_name("nav", "critiq+retry", 2) == "nav__critiq+retry__2"
    assert runs.parse_run_name("nav__critiq+retry__2") == ("nav", "critiq+retry", "2")
    assert runs.parse_run_name("report") is None and runs.parse_run_name("a__b") is None


def fake_build(folder, presets_json):
    """A build folder whose retry_train prints `presets_json` for --list-presets and counts its calls."""
    os.makedirs(folder, exist_ok=True)
    binary = os.path.join(folder, runs.RETRY_TRAIN)
    with open(binary, "w") as f:
        f.write(f"#!/bin/sh\necho x >> '{folder}/calls'\ncat <<'EOF'\n{presets_json}\nEOF\n")
    os.chmod(binary, os.stat(binary).st_mode | stat.S_IXUSR)
    return str(folder)


def test_head_starts_come_from_the_presets_and_are_read_once(tmp_path):
    build = fake_build(tmp_path / "build", '{"bc": {"doc": "", "settings": {"bc_weight": 1.0}},'
                                           ' "fitted": {"doc": "", "settings": {"bc_weight": 2, "init_bc_steps": 5}},'
                                           ' "plain": {"doc": "", "settings": {"steps": 3, "sac": {"hidden": [8]}}}}')
    assert runs.head_starts(build) == {"bc": True, "fitted": False}
    assert runs.presets(build)["plain"]["settings"]["sac"] == {"hidden": [8]}
    assert open(os.path.join(build, "calls")).read() == "x\n"  # one process for the three reads
    cmd = runs.train_command(build, "coin", "critiq+retry", 0, 7, ["--steps", "9"], "fitted", "F")
    assert cmd == [os.path.join(build, "retry_train"), "--task", "coin", "--method", "retry", "--seed", "0",
                   "--eval-seed", "7", "--preset", "fitted", "--bc-dataset", os.path.join("F", "critiq", "dataset"),
                   "--steps", "9"]
    with pytest.raises(runs.RunError, match="unknown head-start preset 'plain' \\(expected bc, fitted\\)"):
        runs.train_command(build, "coin", "critiq+retry", 0, 7, [], "plain", "F")


def test_a_missing_binary_is_named(tmp_path):
    with pytest.raises(runs.RunError, match="retry_train: no such binary .*--build or \\$CRITIQ_BUILD"):
        runs.head_starts(str(tmp_path))
    path = tmp_path / "h.toml"
    path.write_text('name = "h"\ntasks = ["coin"]\nmethods = ["critiq+retry"]\nseeds = [0]\n'
                    'head_start = { coin = "head-start" }\n')
    with pytest.raises(runs.RunError, match="no such binary"):
        experiment.load(str(path), str(tmp_path))
    assert experiment.load(str(path), str(tmp_path), check_presets=False)["head_start"] == {"coin": "head-start"}


@needs_build
def test_the_builds_head_starts():
    """head-start starts ReTRy's actor from the CritiQ student; head-start-64 fits its own first."""
    assert runs.head_starts(BUILD) == {"head-start": True, "head-start-64": False}
    assert runs.presets(BUILD, runs.CRITIQ_TRAIN)["coin-small"]["settings"]["task"] == "coin"
