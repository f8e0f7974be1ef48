#!/usr/bin/env bash
# A fixed set of short runs (every learner, task, the head start and the resume path) for refactors that must
# not change a number.  scripts/compare_runs.sh run BUILD OUT   runs them with BUILD's binaries;
# scripts/compare_runs.sh diff A B   compares two such folders: final.json without its wall-time
# fields, metrics.csv without its time columns, policy.bin byte for byte.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = diff ]; then scripts/setup.sh; exec .venv/bin/critiq-compare-runs "$2" "$3"; fi
[ "${1:-}" = run ] || { echo "usage: $0 run BUILD OUT | diff A B" >&2; exit 2; }
b=$2 out=$3
mkdir -p "$out"
q="--quiet --overwrite"
small_imit="--demos 3 --iterations 2 --rollouts 3 --bc-steps 100 --train-steps 50 --disc-steps 50 --val-episodes 4 --eval-episodes 5"
small_rl="--steps 2000 --rounds 2 --warmup 500 --teacher-episodes 4 --teacher-rollouts 6 --val-episodes 4 --eval-episodes 5"
for m in bc dagger critiq; do
  "$b/critiq_train" --task coin --method $m --seed 1 --out "$out/coin__$m" $q
done
"$b/critiq_train" --task coin --method critiq --query state --seed 2 --out "$out/coin__critiq-state" $q
"$b/critiq_train" --task drawer --method critiq $small_imit --out "$out/drawer__critiq" $q
"$b/critiq_train" --task nav --method dagger --beta 0.3 $small_imit --out "$out/nav__dagger" $q
"$b/critiq_train" --task push --method bc --demos 3 --bc-steps 100 --val-episodes 4 --eval-episodes 5 --out "$out/push__bc" $q
"$b/retry_train" --task coin --method retry --steps 6000 --rounds 3 --warmup 500 --bank-sampling by_level --out "$out/coin__retry" $q
"$b/retry_train" --task drawer --method retry $small_rl --threads 2 --out "$out/drawer__retry" $q
"$b/retry_train" --task push --method sac --n-step 1 --bank-replace reservoir $small_rl --out "$out/push__sac" $q
"$b/retry_train" --task nav --method retry $small_rl --student-from-all --out "$out/nav__retry" $q
"$b/retry_train" --task pendulum --method sac --steps 3000 --rounds 3 --warmup 1000 --eval-episodes 5 --out "$out/pendulum__sac" $q
"$b/retry_train" --task coin --method retry --steps 6000 --rounds 3 --warmup 500 --checkpoint-every-s 0 \
  --stop-after-checkpoints 1 --out "$out/coin__retry-resumed" $q >/dev/null
"$b/retry_train" --resume "$out/coin__retry-resumed" --quiet >/dev/null
for t in drawer push nav; do
  "$b/evaluate" --task $t --policy teacher --episodes 5 --seed 3 --out "$out/${t}__teacher" $q >/dev/null
done
"$b/evaluate" --task drawer --policy teacher --episodes 5 --perturb drawer_friction=1.5,obs_noise=0.01 \
  --random-start-steps 10 --out "$out/drawer__teacher-perturbed" $q >/dev/null
"$b/evaluate" --policy "$out/coin__critiq/policy.bin" --episodes 20 --out "$out/coin__critiq-eval" $q >/dev/null
# The head start (critiq+retry's two presets) and a bank seeded with CritiQ's states.
"$b/retry_train" --task coin --method retry --preset head-start --init-policy "$out/coin__critiq/policy.bin" \
  --bc-dataset "$out/coin__critiq/dataset" $small_rl --out "$out/coin__head-start" $q
"$b/retry_train" --task coin --method retry --preset head-start-64 --bc-dataset "$out/coin__critiq/dataset" \
  --init-bc-steps 300 $small_rl --out "$out/coin__head-start-64" $q
"$b/critiq_train" --task coin --method critiq --save-states $small_imit --out "$out/coin__critiq-states" $q
"$b/retry_train" --task coin --method retry --bank-dataset "$out/coin__critiq-states/dataset" $small_rl \
  --out "$out/coin__retry-bank" $q
# A learned teacher (the teacher's view, hindsight, switched starts, random starts) and the
# learners and evaluations that take it.
"$b/retry_train" --task coin --method sac --view teacher --hindsight --switch-share 0.3 --start-burst-steps 5 \
  --steps 6000 --rounds 3 --warmup 1000 --val-episodes 4 --eval-episodes 5 --out "$out/coin__teacher" $q
"$b/critiq_train" --task coin --method critiq --teacher "$out/coin__teacher/policy.bin" $small_imit \
  --out "$out/coin__critiq-learned" $q
"$b/retry_train" --task coin --method retry --teacher "$out/coin__teacher/policy.bin" $small_rl \
  --out "$out/coin__retry-learned" $q
"$b/evaluate" --policy "$out/coin__teacher/policy.bin" --episodes 20 --random-start-steps 5 \
  --out "$out/coin__teacher-eval" $q >/dev/null
"$b/evaluate" --task coin --policy searcher --teacher "$out/coin__teacher/policy.bin" --episodes 20 \
  --out "$out/coin__searcher-learned" $q >/dev/null
echo "compare_runs: wrote $(ls "$out" | wc -l) run folders to $out"
