"""The package as a user meets it: importable from any folder in the environment, and every
command-line tool's --help exits 0, as a console entry point and as `python -m`."""
import os
import subprocess
import sys

import pytest
from conftest import ROOT

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
    SCRIPTS = tomllib.load(f)["project"]["scripts"]
BIN = os.path.dirname(sys.executable)  # the environment's bin/, where pip put the entry points
# The modules without a command of their own.
LIBRARIES = ("__init__.py", "envs.py", "live.py", "local_backend.py", "progress.py", "ray_backend.py", "runs.py")
# Commands of the peers subpackage (its other files are scripts a command runs).
PEER_COMMANDS = {"critiq_retry.peers.on_tasks"}


def clean_env():
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def test_imports_from_any_folder(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import critiq_retry.policy, critiq_retry.live, critiq_retry;"
                        "print(critiq_retry.ROOT)"], cwd=tmp_path, env=clean_env(), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert os.path.realpath(r.stdout.strip()) == os.path.realpath(ROOT)


def test_every_module_has_an_entry_point():
    modules = {target.split(":")[0] for target in SCRIPTS.values()}
    here = {f"critiq_retry.{f[:-3]}" for f in os.listdir(os.path.join(ROOT, "python", "analysis"))
            if f.endswith(".py") and f not in LIBRARIES}
    here |= PEER_COMMANDS
    assert modules == here
    assert all(name.startswith("critiq-") and target.endswith(":main") for name, target in SCRIPTS.items())


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_of_every_entry_point(name, tmp_path):
    exe = os.path.join(BIN, name)
    assert os.path.exists(exe), f"{name} is not installed beside {sys.executable} (scripts/setup.sh installs it)"
    r = subprocess.run([exe, "--help"], cwd=tmp_path, env=clean_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: " + name), r.stdout
    module = SCRIPTS[name].split(":")[0]
    r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=tmp_path, env=clean_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: "), r.stdout
