#!/usr/bin/env bash
# Sets up, builds, and runs (or completes) the paper experiment: experiments/paper.toml, into
# results/paper/, then docs/results.md and docs/figures/paper/. About 2 hours on 2 cores (an AMD
# EPYC with AVX-512, 2026-12-20: the five paper methods in 94 minutes, critiq+retry after them);
# a killed run resumes from its checkpoint when this is started again. Extra arguments go to critiq-sweep
# (e.g. --jobs 4, --runs-only, --report-only).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
exec .venv/bin/critiq-sweep experiments/paper.toml "$@"
