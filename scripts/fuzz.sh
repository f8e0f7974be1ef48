#!/usr/bin/env bash
# Fuzzes every loader of a file a user can hand in (cpp/fuzz/: policy.bin and the MLP format,
# config.json of both learners, --perturb specs, the ReTRy checkpoint's frame and config, the
# replay buffer, the n-step ring and the SAC state (a recurrent actor's too, and its window
# store), and resuming from either learner's checkpoint
# with any payload: every state loader behind --resume; ReTRy's LoadState on its own; the
# environment server's commands over any channel content) for SECONDS each (default 60) under ASan + UBSan, from seed
# corpora of real files the binaries write. Prints, per target, the corpus size, executions per
# second and whether it found anything; exits 1 on any crash, sanitizer report or timeout.
#   scripts/fuzz.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
targets="policy config perturb checkpoint buffers resume npy state channel"
scripts/sanitize.sh --build-only $(printf 'fuzz_%s ' $targets) >/dev/null  # the sanitizer build's fuzz targets
b=build-asan
seeds=$(mktemp -d)
trap 'rm -rf "$seeds"' EXIT
# Seed corpora: real files from short runs.
build/critiq_train --preset coin-small --method critiq --out "$seeds/imit" --quiet >/dev/null
build/retry_train --preset coin-small --method retry --checkpoint-every-s 0 --stop-after-checkpoints 1 \
  --out "$seeds/rl" --quiet >/dev/null
# Small enough for fuzz_resume to load (its caps): at a round boundary and inside a round.
build/retry_train --preset coin-small --method retry --eval-episodes 5 --val-episodes 5 --checkpoint-every-s 0 \
  --stop-after-checkpoints 1 --out "$seeds/rl_small" --quiet >/dev/null
build/retry_train --preset coin-small --method retry --eval-episodes 5 --val-episodes 5 --request-stop-at 1500 \
  --out "$seeds/rl_inside" --quiet >/dev/null || [ $? -eq 75 ]
build/critiq_train --preset coin-small --method critiq --rollouts 5 --train-steps 100 --bc-steps 100 \
  --disc-steps 100 --eval-episodes 5 --val-episodes 5 --stop-after-checkpoints 2 --out "$seeds/imit_small" \
  --quiet >/dev/null
# A recurrent actor's (fuzz_state's second RunState has its settings).
build/retry_train --preset coin-small --method retry --memory gru --gru-hidden 16 --seq-buffer 4000 \
  --checkpoint-every-s 0 --stop-after-checkpoints 1 --out "$seeds/rl_gru" --quiet >/dev/null
build/critiq_train --preset coin-small --method bc --memory gru --gru-hidden 8 --hidden 16 --bc-steps 20 \
  --eval-episodes 2 --val-episodes 2 --out "$seeds/gru" --quiet >/dev/null
build/retry_train --task push --method sac --steps 1000 --rounds 1 --warmup 500 --val-episodes 1 \
  --eval-episodes 1 --out "$seeds/push" --quiet >/dev/null
mkdir -p fuzz-corpus
for t in $targets; do mkdir -p "fuzz-corpus/$t"; done
cp "$seeds/imit/policy.bin" fuzz-corpus/policy/imitation.bin
cp "$seeds/push/policy.bin" fuzz-corpus/policy/sac.bin
cp "$seeds/gru/policy.bin" fuzz-corpus/policy/gru.bin
cp "$seeds/imit/config.json" fuzz-corpus/config/imitation.json
cp "$seeds/rl/config.json" fuzz-corpus/config/retry.json
cp "$seeds/rl/checkpoint.bin" fuzz-corpus/checkpoint/coin.bin
cp "$seeds/rl_small/checkpoint.bin" fuzz-corpus/resume/retry_boundary.bin
cp "$seeds/rl_inside/checkpoint.bin" fuzz-corpus/resume/retry_inside.bin
cp "$seeds/imit_small/checkpoint.bin" fuzz-corpus/resume/imitation.bin
cp "$seeds/imit/dataset/student_obs.npy" fuzz-corpus/npy/student_obs.npy
.venv/bin/python - "$seeds/rl/checkpoint.bin" fuzz-corpus/state <<'PY'
# The ReTRy checkpoint's payload (fuzz_state loads it into a coin-small RunState): past the frame.
import sys
data = open(sys.argv[1], "rb").read()
open(sys.argv[2] + "/coin_small.bin", "wb").write(data[8 + 4 + 8 + 8:])
PY
.venv/bin/python - "$seeds/rl_gru/checkpoint.bin" fuzz-corpus/state <<'PY'
import sys
data = open(sys.argv[1], "rb").read()
open(sys.argv[2] + "/coin_small_gru.bin", "wb").write(data[8 + 4 + 8 + 8:])
PY
# The environment server's channel (fuzz_channel's input: the server, the command count - 1,
# then the arrays from the mask on, the command codes last): the arrays of 2 envs after a
# reset, 5 teacher steps and a save, then "restore, step".
.venv/bin/python - fuzz-corpus/channel <<'PY'
import sys
import numpy as np
from critiq_retry import envs
for which, task in enumerate(("drawer", "coin")):
    server = envs.EnvServer(task, num_envs=2)
    c = server.channel
    c.mask[:] = 1
    c.context[:] = -1
    c.seed_mode[:] = 1
    c.call(envs.RESET)
    for _ in range(5):
        c.call(envs.EXPERT)
        c.call(envs.STEP)
    c.call(envs.SAVE)
    start = int(np.frombuffer(c._mm, dtype="<u8", count=1, offset=112)[0])
    data = bytes([which, 1]) + bytes(c._mm[start:]) + bytes([envs.STEP, envs.RESTORE])
    open(f"{sys.argv[1]}/{task}_restore_step", "wb").write(data)
    server.close()
PY
printf 'drawer_friction=4' > fuzz-corpus/perturb/a
printf 'block_mass=4,block_friction=5,obs_noise=0.005' > fuzz-corpus/perturb/b
printf 'actuator_gain=0.5,obs_noise=0.0025' > fuzz-corpus/perturb/c
.venv/bin/python - "$seeds/rl/checkpoint.bin" fuzz-corpus/buffers <<'PY'
# The replay buffer's section of a real checkpoint: from its magic to the end.
import sys
data = open(sys.argv[1], "rb").read()
i = data.find(b"CRQRPLY")
if i >= 0:
    open(sys.argv[2] + "/replay.bin", "wb").write(data[i:])
PY
.venv/bin/python - "$seeds/rl_gru/checkpoint.bin" fuzz-corpus/buffers <<'PY'
# A recurrent actor's sections: its SAC state (with the GRU) and its window store.
import sys
data = open(sys.argv[1], "rb").read()
for magic, name in ((b"CRQSAC", "sac_gru.bin"), (b"CRQSEQ", "windows.bin")):
    i = data.find(magic)
    if i >= 0:
        open(sys.argv[2] + "/" + name, "wb").write(data[i:])
PY
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp:print_suppressions=0
status=0
printf '| target | corpus files | executions | executions/s | result |\n|---|---|---|---|---|\n'
for t in $targets; do
  log=$(mktemp)
  if "$b/fuzz_$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="fuzz-corpus/$t-" "fuzz-corpus/$t" >"$log" 2>&1; then
    result=clean
  else
    result="FOUND (see fuzz-corpus/$t-*)"
    status=1
    tail -30 "$log" >&2
  fi
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  printf '| fuzz_%s | %s | %s | %s | %s |\n' "$t" "$(ls "fuzz-corpus/$t" | wc -l)" "$execs" \
    "$(( execs / seconds ))" "$result"
  rm -f "$log"
done
exit $status
