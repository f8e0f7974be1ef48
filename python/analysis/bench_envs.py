"""The Gymnasium adapter's cost per step beside bench_sim's in-process step, in one run:

    critiq-bench-envs --task drawer [--steps 3000] [--repeats 3]

Each repeat times, one after another: `bench_sim --task T` (env steps with random actions, both
views read every step), then SearchEnv stepped through the same episodes with the same actions
(the same states; the student view returned, the teacher view and flags in info), the same through gym.make's wrappers, and a SearchVectorEnv
of --num-envs environments served by --threads threads. The fastest of the repeats counts for
each (the machines are shared: single timings vary by a third). The server's own time running the
commands (the channel's busy counter) splits the adapter's step into simulation and round trip. Prints a line per kind and one JSON line (per-step microseconds, the adapter's cost above
bench_sim's step, the vector env's speedup over the single env)."""
import argparse
import json
import os
import sys
import time

import numpy as np

from critiq_retry import BUILD_HELP, build_dir
from critiq_retry.runs import last_json


def bench_sim(build, task, steps):
    return last_json([os.path.join(build, "bench_sim"), "--task", task, "--steps", str(steps),
                      "--repeats", "1"])["env_steps_per_s"]


_M64 = (1 << 64) - 1


def bench_sim_actions(steps, action_dim):
    """The actions bench_sim steps with: Rng(1)'s Uniform(-1, 1) as float32 (cpp/sim/rng.h:
    xoshiro256** seeded by SplitMix64)."""
    x, state = 1, []
    for _ in range(4):
        x = (x + 0x9E3779B97F4A7C15) & _M64
        z = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
        state.append(z ^ (z >> 31))
    s0, s1, s2, s3 = state
    out = np.empty(steps * action_dim, dtype=np.float64)
    for i in range(out.size):
        r = (((((s1 * 5) & _M64) << 7 | ((s1 * 5) & _M64) >> 57) & _M64) * 9) & _M64
        t = (s1 << 17) & _M64
        s2 ^= s0
        s3 ^= s1
        s1 ^= s2
        s0 ^= s3
        s2 ^= t
        s3 = ((s3 << 45) | (s3 >> 19)) & _M64
        out[i] = -1.0 + 2.0 * ((r >> 11) * 2.0**-53)
    return out.astype(np.float32).reshape(steps, action_dim)


def time_single(env, actions):
    """Steps through bench_sim's episodes (raw episode seeds 0, 1, ...) with its actions: the
    same states. Returns (env steps/s, the server's busy seconds per step)."""
    episode = 0
    env.reset(options={"episode_seed": episode})
    busy0, _ = env.unwrapped._c.busy()
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        _, _, terminated, truncated, _ = env.step(a)
        if (terminated or truncated) and i + 1 < len(actions):
            episode += 1
            env.reset(options={"episode_seed": episode})
    wall = time.perf_counter() - t0
    return len(actions) / wall, (env.unwrapped._c.busy()[0] - busy0) / len(actions)


def time_vector(env, steps, seed):
    calls = max(1, steps // env.num_envs)
    actions = np.random.default_rng(seed).uniform(-1, 1, (calls,) + env.action_space.shape).astype(np.float32)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return calls * env.num_envs / (time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="critiq-bench-envs", description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="drawer", help="task (default drawer)")
    ap.add_argument("--steps", type=int, default=3000, help="env steps per timing (default 3000)")
    ap.add_argument("--repeats", type=int, default=7, help="timings of each kind; the fastest counts (default 7)")
    ap.add_argument("--num-envs", type=int, default=8, help="the vector env's environments (default 8)")
    ap.add_argument("--threads", type=int, default=2, help="the vector env's server threads (default 2)")
    ap.add_argument("--build", default=None, help=BUILD_HELP)
    args = ap.parse_args(argv)
    import gymnasium as gym

    from critiq_retry import envs
    build = args.build or build_dir()
    single = envs.SearchEnv(args.task, build=build)
    wrapped = gym.make(f"critiq/{envs.TASK_IDS[args.task]}-v0", build=build)
    vector = envs.SearchVectorEnv(args.task, num_envs=args.num_envs, threads=args.threads, build=build)
    best = {"bench_sim": 0.0, "adapter": 0.0, "gym_make": 0.0, "vector": 0.0}
    server_busy = 1e30
    actions = bench_sim_actions(args.steps, single.action_space.shape[0])
    try:
        for rep in range(args.repeats):
            best["bench_sim"] = max(best["bench_sim"], bench_sim(build, args.task, args.steps))
            rate, busy = time_single(single, actions)
            best["adapter"], server_busy = max(best["adapter"], rate), min(server_busy, busy)
            best["gym_make"] = max(best["gym_make"], time_single(wrapped, actions)[0])
            best["vector"] = max(best["vector"], time_vector(vector, args.steps, rep))
    finally:
        single.close()
        wrapped.close()
        vector.close()
    us = {k: 1e6 / v for k, v in best.items()}
    out = {"task": args.task, "steps": args.steps, "repeats": args.repeats, "num_envs": args.num_envs,
           "threads": args.threads, "steps_per_s": best, "us_per_step": us,
           "adapter_cost_us": us["adapter"] - us["bench_sim"], "gym_make_cost_us": us["gym_make"] - us["bench_sim"],
           "server_busy_us": server_busy * 1e6,
           "vector_speedup": best["vector"] / best["adapter"]}
    print(f"{args.task}: bench_sim {best['bench_sim']:.0f} steps/s ({us['bench_sim']:.1f} us/step); "
          f"SearchEnv {best['adapter']:.0f} ({us['adapter']:.1f} us, +{out['adapter_cost_us']:.1f} us; the server "
          f"busy {out['server_busy_us']:.1f} us of it); "
          f"gym.make {best['gym_make']:.0f} ({us['gym_make']:.1f} us, +{out['gym_make_cost_us']:.1f} us); "
          f"vector of {args.num_envs} on {args.threads} threads {best['vector']:.0f} steps/s "
          f"({out['vector_speedup']:.2f}x the single env)")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
