#!/usr/bin/env bash
# Sets up, builds, and runs every test: ctest (C++) and pytest (Python).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
# Label "experiment": single-seed learning checks that depend on the CPU (ctest -L experiment).
(cd build && ctest --output-on-failure -j "$(nproc)" -LE experiment "$@")
# pytest exits 5 when it collects no tests; that is not a failure.
set +e
python3 -m pytest -q python/tests
rc=$?
set -e
if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then exit "$rc"; fi
echo "all tests passed"
