"""Our SAC against RLtools' on the same work, side by side in one run: Pendulum, 64 x 64 actor and
critics, batch 256, one update per env step, one thread each, the same steps and warm-up.

    critiq-bench-peers [--steps 20000] [--warmup 1000] [--hidden 64]
        [--repeats 3] [--build build] [--peer python/analysis/peers/rltools_sac.py]
    critiq-bench-peers --native [--repeats 5]

--gru IN,HIDDEN puts PyTorch's nn.GRU (peers/torch_gru.py, under --torch-python, a Python with
torch) beside `bench_mlp --gru IN,HIDDEN`: training steps/s through --seq-len steps of
--gru-batch sequences, and one-step inference calls/s, one thread each, alternating.

--native puts RLtools' own C++ benchmark (peers/rltools_native.py: its Pendulum SAC in BENCHMARK
mode, built from its headers with OpenBLAS, -Ofast -march=native: 10,000 steps, batch 100, 100
warm-up steps, 64 x 64) beside `bench_sac --steps 10000 --warmup 100 --batch 100`, the same
shapes, instead of its Python package.

Each repeat runs `build/bench_sac` and the peer script (peers/rltools_sac.py, RLtools' own
Python package, C++ with OpenBLAS, gymnasium's Pendulum-v1) one after the other, alternating
which goes first, with OMP/OpenBLAS held to one thread. It prints one row per repeat with both
env steps/s (whole training loop, warm-up included, as each reports it) and their ratio, then
the medians, then one line of JSON. The peer needs `.venv/bin/python -m pip install rltools
gymnasium` (in the project's environment) and Debian's libopenblas-dev; RLtools compiles its C++ on first use of a step count (about 15 s,
before its clock starts). Run it with nothing else on the machine.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

from critiq_retry import BUILD_HELP, build_dir
from critiq_retry.runs import last_json

PEER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers", "rltools_sac.py")
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def ours(build, steps, warmup, hidden, batch=256):
    r = last_json([os.path.join(build, "bench_sac"), "--steps", str(steps), "--warmup", str(warmup),
                   "--hidden", str(hidden), str(hidden), "--batch", str(batch), "--seconds", "0.001"])
    return {"env_steps_per_s": r["env_steps_per_s"], "return": r["final_return"]}


def peer(script, steps, hidden):
    env = dict(os.environ, **ONE_THREAD)
    r = last_json([sys.executable, script, str(steps), str(hidden)], env=env)
    return {"env_steps_per_s": r["env_steps_per_s"], "return": r["eval_return"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20000, help="env steps per training run")
    p.add_argument("--warmup", type=int, default=1000, help="random-action steps before updates (RLtools' N_WARMUP_STEPS)")
    p.add_argument("--hidden", type=int, default=64, help="width of the two hidden layers of actor and critics")
    p.add_argument("--repeats", type=int, default=3, help="runs of each, interleaved")
    p.add_argument("--build", default=build_dir(), help="folder with bench_sac (default: $CRITIQ_BUILD, else <repo>/build)")
    p.add_argument("--peer", default=PEER, help="the peer script (prints one JSON line)")
    p.add_argument("--native", action="store_true",
                   help="RLtools' native C++ benchmark at its shapes (batch 100, 10,000 steps), not its Python package")
    p.add_argument("--gru", help="INPUT,HIDDEN: our GRU layer beside PyTorch's nn.GRU (not SAC)")
    p.add_argument("--seq-len", type=int, default=16, help="--gru: steps per sequence, backpropagated through")
    p.add_argument("--gru-batch", type=int, default=32, help="--gru: sequences per batch")
    p.add_argument("--seconds", type=float, default=2.0, help="--gru: time per measurement (median of 5)")
    p.add_argument("--torch-python", default=sys.executable, help="--gru: a Python with torch")
    args = p.parse_args(argv)
    if args.native:
        return native(args)
    if args.gru:
        return gru(args)
    if args.steps < 2 or args.repeats < 1 or args.hidden < 1 or not 0 <= args.warmup < args.steps:
        p.error("--steps >= 2, --repeats >= 1, --hidden >= 1 and 0 <= --warmup < --steps")
    if not os.path.isfile(os.path.join(args.build, "bench_sac")):
        p.error(f"no bench_sac in {args.build} (scripts/build.sh builds it)")
    if not os.path.isfile(args.peer):
        p.error(f"no peer script at {args.peer}")
    if args.peer == PEER:
        probe = subprocess.run([sys.executable, "-c", "import rltools, gymnasium"], capture_output=True)
        if probe.returncode != 0:
            p.error(f"RLtools is not installed: {sys.executable} -m pip install rltools gymnasium "
                    "(and apt-get install libopenblas-dev)")
    try:
        print(f"SAC on Pendulum, {args.hidden} x {args.hidden}, batch 256, one update per step, "
              f"{args.steps} steps ({args.warmup} warm-up), one thread each", flush=True)
        print("| repeat | ours env steps/s | peer env steps/s | ours / peer | ours return | peer return |")
        print("|---|---|---|---|---|---|")
        rows = []
        for k in range(args.repeats):
            if k % 2 == 0:  # alternate which of the two runs first
                a = ours(args.build, args.steps, args.warmup, args.hidden)
                b = peer(args.peer, args.steps, args.hidden)
            else:
                b = peer(args.peer, args.steps, args.hidden)
                a = ours(args.build, args.steps, args.warmup, args.hidden)
            ratio = a["env_steps_per_s"] / b["env_steps_per_s"]
            rows.append((a, b, ratio))
            print(f"| {k} | {a['env_steps_per_s']:.0f} | {b['env_steps_per_s']:.0f} | {ratio:.2f} | "
                  f"{a['return']:.1f} | {b['return']:.1f} |", flush=True)
    except (RuntimeError, OSError) as e:
        sys.stderr.write(f"bench_peers: {e}\n")
        return 1
    med_a = statistics.median(r[0]["env_steps_per_s"] for r in rows)
    med_b = statistics.median(r[1]["env_steps_per_s"] for r in rows)
    med_ratio = statistics.median(r[2] for r in rows)
    print(f"| median | {med_a:.0f} | {med_b:.0f} | {med_ratio:.2f} | | |")
    print(json.dumps({"bench": "sac_vs_peer", "steps": args.steps, "warmup": args.warmup,
                      "hidden": args.hidden, "ours_env_steps_per_s": med_a,
                      "peer_env_steps_per_s": med_b, "ratio": med_ratio,
                      "repeats": [{"ours": a, "peer": b, "ratio": r} for a, b, r in rows]}))
    return 0


def gru(args):
    """--gru: bench_mlp's GRU beside torch's nn.GRU on the same shapes, alternating."""
    try:
        inp, hidden = (int(v) for v in args.gru.split(","))
    except ValueError:
        sys.stderr.write(f"error: --gru '{args.gru}' must be INPUT,HIDDEN\n")
        return 2
    if not os.path.isfile(os.path.join(args.build, "bench_mlp")):
        sys.stderr.write(f"error: no bench_mlp in {args.build} (scripts/build.sh builds it)\n")
        return 1
    shape = ["--gru", args.gru, "--seq-len", str(args.seq_len), "--gru-batch", str(args.gru_batch),
             "--seconds", str(args.seconds)]
    script = os.path.join(os.path.dirname(PEER), "torch_gru.py")
    env = dict(os.environ, **ONE_THREAD)
    try:
        print(f"GRU {inp}-{hidden}: training through {args.seq_len} steps of {args.gru_batch} sequences (MSE on "
              "every output, Adam), and one step of one sample; one thread each", flush=True)
        print("| repeat | ours train steps/s | torch train steps/s | ours / torch | ours infer/s | torch infer/s "
              "| ours / torch |")
        print("|---|---|---|---|---|---|---|")
        rows = []
        for k in range(args.repeats):
            runs_ = [lambda: last_json([os.path.join(args.build, "bench_mlp")] + shape, env=env)["gru_results"][0],
                     lambda: last_json([args.torch_python, script] + shape, env=env)]
            got = [None, None]
            for i in ((0, 1) if k % 2 == 0 else (1, 0)):
                got[i] = runs_[i]()
            a, b = got
            rows.append((a, b))
            print(f"| {k} | {a['train_steps_per_s']:.0f} | {b['train_steps_per_s']:.0f} | "
                  f"{a['train_steps_per_s'] / b['train_steps_per_s']:.2f} | {a['infer_calls_per_s']:.0f} | "
                  f"{b['infer_calls_per_s']:.0f} | {a['infer_calls_per_s'] / b['infer_calls_per_s']:.2f} |", flush=True)
    except (RuntimeError, OSError) as e:
        sys.stderr.write(f"bench_peers: {e}\n")
        return 1
    train = statistics.median(a["train_steps_per_s"] / b["train_steps_per_s"] for a, b in rows)
    infer = statistics.median(a["infer_calls_per_s"] / b["infer_calls_per_s"] for a, b in rows)
    print(f"| median | | | {train:.2f} | | | {infer:.2f} |")
    print(json.dumps({"bench": "gru_vs_torch", "input": inp, "hidden": hidden, "seq_len": args.seq_len,
                      "gru_batch": args.gru_batch, "train_ratio": train, "infer_ratio": infer,
                      "torch": rows[0][1].get("torch"), "repeats": [{"ours": a, "torch": b} for a, b in rows]}))
    return 0


def native(args):
    """--native: bench_sac at RLtools' benchmark shapes beside that benchmark, alternating."""
    from critiq_retry.peers import rltools_native
    if not os.path.isfile(os.path.join(args.build, "bench_sac")):
        sys.stderr.write(f"error: no bench_sac in {args.build} (scripts/build.sh builds it)\n")
        return 1
    steps, warmup, batch, hidden = rltools_native.STEPS, 100, 100, 64
    try:
        binary, commit, compiler = rltools_native.build(os.path.join(args.build, "peers"))
        print(f"SAC on Pendulum at RLtools' benchmark shapes: {hidden} x {hidden}, batch {batch}, {steps} steps "
              f"({warmup} warm-up), one thread each; RLtools headers at {commit[:12]}, {compiler}", flush=True)
        print("| repeat | ours env steps/s | RLtools native env steps/s | ours / RLtools |")
        print("|---|---|---|---|")
        rows = []
        for k in range(args.repeats):
            runs_ = [lambda: ours(args.build, steps, warmup, hidden, batch), lambda: rltools_native.run(binary)]
            got = [None, None]
            for i in ((0, 1) if k % 2 == 0 else (1, 0)):  # alternate which of the two runs first
                got[i] = runs_[i]()
            a, b = got
            rows.append((a["env_steps_per_s"], b["env_steps_per_s"]))
            print(f"| {k} | {a['env_steps_per_s']:.0f} | {b['env_steps_per_s']:.0f} | "
                  f"{a['env_steps_per_s'] / b['env_steps_per_s']:.2f} |", flush=True)
    except (RuntimeError, OSError) as e:
        sys.stderr.write(f"bench_peers: {e}\n")
        return 1
    med_a, med_b = statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows)
    ratio = statistics.median(r[0] / r[1] for r in rows)
    print(f"| median | {med_a:.0f} | {med_b:.0f} | {ratio:.2f} |")
    print(json.dumps({"bench": "sac_vs_rltools_native", "steps": steps, "warmup": warmup, "batch": batch,
                      "hidden": hidden, "rltools_commit": commit, "compiler": compiler,
                      "ours_env_steps_per_s": med_a, "peer_env_steps_per_s": med_b, "ratio": ratio,
                      "repeats": [{"ours": a, "peer": b} for a, b in rows]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
