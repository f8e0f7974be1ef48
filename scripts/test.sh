#!/usr/bin/env bash
# Sets up, builds, and runs every test: ctest (C++) and pytest (Python, in .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
# Label "experiment": checks too long for CI, run with ctest -L experiment (none at present).
(cd build && ctest --output-on-failure -j "$(nproc)" -LE experiment "$@")
# pytest exits 5 when it collects no tests; that is not a failure.
set +e
.venv/bin/python -m pytest -q python/tests
rc=$?
set -e
if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then exit "$rc"; fi
echo "all tests passed"
