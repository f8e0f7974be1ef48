#!/usr/bin/env bash
# Installs what the engine needs (Debian packages, Python packages); quiet when all is present.
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(build-essential cmake ninja-build pkg-config libmujoco-dev libqhull-dev libeigen3-dev
      libosmesa6-dev libgtest-dev libcli11-dev nlohmann-json3-dev libpng-dev ffmpeg)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if ! python3 -c "import numpy, matplotlib, pytest, scipy, tqdm" 2>/dev/null; then
  echo "setup: installing python requirements"
  python3 -m pip install -q -r python/requirements.txt
fi
