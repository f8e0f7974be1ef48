#!/usr/bin/env bash
# The experiment runner under random kills: experiments/smoke.toml undisturbed, then again while
# trainers and the runner are killed 20 times (SIGKILL and SIGTERM, seeded), then both compared
# run folder by run folder (final.json, metrics.csv, policy.bin) and report by report.
#   scripts/chaos.sh [--kills 20] [--seed 0] [--backend local|ray] [--out DIR] [--experiment FILE]
# A benchmark, not a test: about 2 x the experiment's time. Exits 1 on any difference.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh >/dev/null
exec .venv/bin/python -m critiq_retry.chaos "$@"
