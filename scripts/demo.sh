#!/usr/bin/env bash
# The main job on a small budget: sets up and builds, evaluates every task's teacher (plain and
# from perturbed starts) beside a random policy, trains BC and CritiQ on drawer and ReTRy on a
# small budget (a few minutes each), prints their evaluations side by side and draws the
# figures of these runs.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
out=${1:-runs/demo}
mkdir -p "$out"
for task in drawer push nav; do
  build/evaluate --task "$task" --policy teacher --episodes 100 --seed 0 --quiet \
    --out "$out/${task}__teacher__0" --overwrite
  build/evaluate --task "$task" --policy teacher --episodes 100 --seed 1 --random-start-steps 30 \
    --quiet --out "$out/${task}__teacher-perturbed__1" --overwrite
  build/evaluate --task "$task" --policy random --episodes 100 --seed 0 --quiet \
    --out "$out/${task}__random__0" --overwrite
done
for method in bc critiq; do
  build/critiq_train --task drawer --method "$method" --seed 0 \
    --out "$out/drawer__${method}__0" --overwrite
done
# ReTRy on a small budget (the results table in README used 200,000 steps).
build/retry_train --task drawer --method retry --seed 0 --steps 60000 --rounds 4 --threads 2 \
  --out "$out/drawer__retry__0" --overwrite
.venv/bin/critiq-report "$out" --out "$out/report"
