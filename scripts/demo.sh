#!/usr/bin/env bash
# Sets up, builds, and runs the main job on a small budget: each task's teacher evaluated over
# 100 fixed-seed episodes (plain and from perturbed starts) beside a random policy.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh
out=${1:-runs/demo}
mkdir -p "$out"
for task in drawer push nav; do
  for policy in teacher random; do
    build/evaluate --task "$task" --policy "$policy" --episodes 100 --seed 0 --quiet \
      --out "$out/${task}__${policy}__0" --overwrite
  done
  build/evaluate --task "$task" --policy teacher --episodes 100 --seed 1 --random-start-steps 30 \
    --quiet --out "$out/${task}__teacher_perturbed__1" --overwrite
done
echo "results in $out/*/final.json"
