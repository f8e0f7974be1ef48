#!/usr/bin/env bash
# Installs what the engine needs: Debian packages, then the Python package critiq_retry
# (pyproject.toml) in editable mode, with what the tests need, into the virtual environment .venv
# at the repository root (made with `python3 -m venv`; Debian's python3-venv from apt when that
# is missing). Nothing is written outside the repository but the apt packages. Quiet and fast
# when all is present. Activate the environment with `source .venv/bin/activate`.
#
# scripts/setup.sh --peers makes .venv-peers instead: the package with the peer learners that run
# on our tasks (critiq-peers: torch, stable-baselines3, imitation; about 6 GB, PyPI's torch brings
# CUDA's libraries). It is a second environment because imitation 1.0 pins Gymnasium 0.29, while
# .venv keeps the current Gymnasium for the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"

debs=(build-essential cmake ninja-build pkg-config libmujoco-dev libqhull-dev libeigen3-dev
      libosmesa6-dev libgtest-dev libcli11-dev nlohmann-json3-dev libpng-dev ffmpeg python3)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
apt_updated=""
apt_install() {
  echo "setup: installing $*"
  if [ -z "$apt_updated" ]; then $SUDO apt-get update -qq; apt_updated=1; fi
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$@" >/dev/null
}
if [ ${#missing[@]} -gt 0 ]; then apt_install "${missing[@]}"; fi

venv=.venv
extras="ray,tensorboard,gym,test"
if [ "${1:-}" = "--peers" ]; then
  venv=.venv-peers
  extras="gym,peers"
elif [ $# -gt 0 ]; then
  echo "usage: scripts/setup.sh [--peers]" >&2
  exit 2
fi
stamp="$venv/.critiq-installed"  # what was installed: the hash of pyproject.toml and the extras
want="$(sha256sum pyproject.toml | cut -d' ' -f1) $extras"

# A usable environment: its python runs, it is this folder's (not one moved here with a clone)
# and the package imports from this repository.
usable() {
  "$venv/bin/python" - "$PWD" "$venv" 2>/dev/null <<'PY'
import os, sys
root = os.path.realpath(sys.argv[1])
assert os.path.realpath(sys.prefix) == os.path.join(root, sys.argv[2])
import critiq_retry
assert os.path.realpath(critiq_retry.ROOT) == root
PY
}
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && usable; then
  exit 0
fi

if [ -e "$venv" ] && ! "$venv/bin/python" - "$PWD" "$venv" 2>/dev/null <<'PY'
import os, sys
assert os.path.realpath(sys.prefix) == os.path.join(os.path.realpath(sys.argv[1]), sys.argv[2])
PY
then
  echo "setup: $venv is broken or not this folder's; making it again"
  rm -rf "$venv"
fi
if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating $venv with $(command -v python3) ($(python3 --version 2>&1))"
  if ! python3 -m venv "$venv" >/dev/null 2>&1; then
    rm -rf "$venv"  # Debian's python3 has no ensurepip without python3-venv
    apt_install python3-venv
    python3 -m venv "$venv"
  fi
fi
echo "setup: installing the Python package (editable, extras $extras) into $venv"
# No cache, and its temporary files inside .venv: nothing written outside the repository.
mkdir -p "$venv/tmp"
TMPDIR="$PWD/$venv/tmp" "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-cache-dir \
  -e ".[$extras]"
rm -rf "$venv/tmp"
usable || { echo "setup: critiq_retry does not import from $venv after installing it" >&2; exit 1; }
echo "$want" > "$stamp"
