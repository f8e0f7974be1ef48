"""Peer learners on our tasks through the Gymnasium adapter (critiq_retry.envs): the `imitation`
library's BC and DAgger with our scripted teacher as the expert, and stable-baselines3's SAC, each
at our binaries' budget and tested on the same 100 episodes of the test seed as our runs.

    critiq-peers run --method imitation-bc --task drawer --seed 0 --out results/peers/drawer__imitation-bc__0
    critiq-peers sweep [--methods ...] [--tasks ...] [--seeds 0 1 2] [--jobs 2] [--root results/peers]
    critiq-peers table [--root results/peers] [--ours results/paper] [--out docs/peers.md]

The peers need torch, stable-baselines3 and imitation: `scripts/setup.sh --peers` makes
.venv-peers with them (imitation 1.0 pins Gymnasium 0.29, so they live apart from .venv).
A run writes OUT/config.json first and OUT/final.json last (the same fields as our runs' where
they mean the same: success_rate, exploration_level, teacher_queries, train_wall_time_s,
train_env_steps, ...); a folder with its final.json is done and skipped by the sweep. An SB3 SAC
run keeps OUT/checkpoint every 50,000 steps and continues from it when started again (with fresh
episodes, so a resumed run is not bit for bit an unbroken one); the checkpoint goes with final.json.

Budgets, as our binaries' defaults (results/paper's config.json):
- imitation-bc: 30 teacher demonstrations at the evaluation horizon, 3,000 minibatches of 256,
  a 256 x 256 x 256 policy, Adam at 1e-3 (BC's loss is imitation's own: the Gaussian policy's
  log-likelihood with its entropy term, not our mean squared error).
- imitation-dagger: the same BC round, then 10 rounds of 20 episodes of the student (beta 0: the
  teacher labels every visited state, never acts), 1,000 minibatches after each round.
- sb3-sac: our SAC's steps (600,000 on drawer and push, 1,000,000 on nav: `retry_train --method
  sac --print-config`), its discount, 64 x 64 networks, batch 128, 5,000 warm-up steps, one update
  per step, observations normalised (VecNormalize). SB3 has no n-step returns (ours: 5).
Every run uses one thread (torch.set_num_threads(1)), as our runs in results/paper do.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from critiq_retry import ROOT, build_dir
from critiq_retry.runs import write_atomic

PEER_METHODS = ("imitation-bc", "imitation-dagger", "sb3-sac")
PEER_TASKS = ("drawer", "push", "nav")
OURS = {"imitation-bc": "bc", "imitation-dagger": "dagger", "sb3-sac": "sac"}
TEST_SEED, TEST_EPISODES = 12345, 100
DEMOS, BC_BATCHES, ROUNDS, ROUND_EPISODES, ROUND_BATCHES = 30, 3000, 10, 20, 1000
HIDDEN, BATCH, LR = [256, 256, 256], 256, 1e-3


def our_sac_config(task, build):
    r = subprocess.run([os.path.join(build, "retry_train"), "--method", "sac", "--task", task, "--print-config"],
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def evaluate(predict, task, build):
    """The policy on the test seed's 100 episodes at the evaluation horizon (evaluate's
    episodes): success rate, mean return and length, exploration level, histogram of options tried."""
    from critiq_retry import envs
    env = envs.SearchEnv(task, horizon="eval", build=build)
    successes, returns, lengths, tried_counts = 0, [], [], []
    try:
        for ep in range(TEST_EPISODES):
            obs, info = env.reset(seed=TEST_SEED) if ep == 0 else env.reset()
            total, done = 0.0, False
            while not done:
                obs, r, terminated, truncated, info = env.step(predict(obs))
                total += r
                done = terminated or truncated
            successes += info["success"]
            returns.append(total)
            lengths.append(info["steps"])
            tried_counts.append(int(info["tried"].sum()))
    finally:
        env.close()
    hist = np.bincount(tried_counts, minlength=env.num_options + 1).tolist()
    return {"success_rate": successes / TEST_EPISODES, "mean_return": float(np.mean(returns)),
            "mean_length": float(np.mean(lengths)), "exploration_level": max(tried_counts),
            "explored_histogram": hist, "episodes": TEST_EPISODES, "eval_seed": TEST_SEED}


class ExpertVecEnv:
    """A DummyVecEnv of SearchEnvs that counts env steps; expert(obs) asks each environment's
    scripted teacher for its current state (the teacher reads its own view, not obs)."""

    def __init__(self, task, build, horizon, seed, n=1):
        from stable_baselines3.common.vec_env import DummyVecEnv
        from imitation.data.wrappers import RolloutInfoWrapper
        from critiq_retry import envs
        self.envs = [envs.SearchEnv(task, horizon=horizon, build=build) for _ in range(n)]
        self.venv = DummyVecEnv([lambda e=e: RolloutInfoWrapper(e) for e in self.envs])
        self.venv.seed(seed)
        self.queries = 0

    def expert(self, obs, state=None, episode_start=None):
        self.queries += len(self.envs)
        return np.stack([e.expert_action() for e in self.envs]), None

    def close(self):
        self.venv.close()


def run_imitation(method, task, seed, build):
    import torch
    from imitation.algorithms import bc
    from imitation.algorithms.dagger import DAggerTrainer
    from imitation.data import rollout
    from stable_baselines3.common.policies import ActorCriticPolicy
    import tempfile

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    # Our imitation learners collect at the evaluation horizon (critiq_train --horizon 0).
    venv = ExpertVecEnv(task, build, "eval", seed)
    space_env = venv.envs[0]
    policy = ActorCriticPolicy(space_env.observation_space, space_env.action_space, lambda _: LR,
                               net_arch=HIDDEN)
    trainer = bc.BC(observation_space=space_env.observation_space, action_space=space_env.action_space,
                    policy=policy, batch_size=BATCH, optimizer_kwargs={"lr": LR}, rng=rng)
    env_steps = 0
    t0 = time.perf_counter()
    if method == "imitation-bc":
        trajs = rollout.generate_trajectories(venv.expert, venv.venv, rollout.make_sample_until(min_episodes=DEMOS),
                                              rng=rng)[:DEMOS]
        env_steps = sum(len(t.acts) for t in trajs)
        venv.queries = env_steps
        trainer.set_demonstrations(rollout.flatten_trajectories(trajs))
        trainer.train(n_batches=BC_BATCHES, log_interval=10**9, progress_bar=False)
    else:
        with tempfile.TemporaryDirectory() as scratch:
            dagger = DAggerTrainer(venv=venv.venv, scratch_dir=scratch, bc_trainer=trainer, rng=rng,
                                   beta_schedule=lambda round_num: 1.0 if round_num == 0 else 0.0)
            for rnd in range(ROUNDS + 1):
                collector = dagger.create_trajectory_collector()
                episodes = DEMOS if rnd == 0 else ROUND_EPISODES
                trajs = rollout.generate_trajectories(venv.expert, collector,
                                                      rollout.make_sample_until(min_episodes=episodes), rng=rng)
                env_steps += sum(len(t.acts) for t in trajs)
                dagger.extend_and_update(dict(n_batches=BC_BATCHES if rnd == 0 else ROUND_BATCHES,
                                              log_interval=10**9, progress_bar=False))
    wall = time.perf_counter() - t0
    queries = venv.queries
    venv.close()
    predict = lambda obs: trainer.policy.predict(obs, deterministic=True)[0]  # noqa: E731
    return {"train_wall_time_s": wall, "train_env_steps": env_steps, "teacher_queries": queries,
            "teacher_env_steps": queries}, predict, {
        "demos": DEMOS, "bc_batches": BC_BATCHES, "rounds": ROUNDS if method != "imitation-bc" else 0,
        "round_episodes": ROUND_EPISODES, "round_batches": ROUND_BATCHES, "hidden": HIDDEN, "batch": BATCH,
        "lr": LR, "horizon": "eval"}


CHECKPOINT_STEPS = 50_000


def run_sac(task, seed, build, steps, out):
    """SB3's SAC for `steps` env steps. Every CHECKPOINT_STEPS it keeps OUT/checkpoint (model,
    replay buffer, normalisation, steps done, wall time so far; state.json written last names the
    files), and a run started on a folder with one continues from it: a resumed run goes on with
    fresh episodes (the environments restart, seeded by the steps done), so it is not bit for bit
    the run that was not stopped, as SB3 keeps no environment state."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    from critiq_retry import envs

    ours = our_sac_config(task, build)
    steps = steps or ours["steps"]
    gamma = ours["sac"]["gamma"]
    torch.manual_seed(seed)
    env = envs.SearchEnv(task, build=build)  # our SAC trains at the training horizon
    venv = DummyVecEnv([lambda: env])
    settings = {"steps": steps, "gamma": gamma, "net_arch": ours["sac"]["hidden"], "batch": ours["batch"],
                "learning_starts": ours["warmup"], "buffer": ours["buffer"], "lr": ours["sac"]["actor_lr"],
                "tau": ours["sac"]["tau"], "train_freq": 1, "gradient_steps": 1, "normalize": True,
                "checkpoint_steps": CHECKPOINT_STEPS}
    ckpt = os.path.join(out, "checkpoint")
    state = _load_json(os.path.join(ckpt, "state.json"))
    if state and state.get("settings") != settings:
        raise SystemExit(f"error: '{ckpt}' was written with other settings (remove it to start again)")
    done, wall = (state["steps_done"], state["train_wall_time_s"]) if state else (0, 0.0)
    if state:
        venv = VecNormalize.load(os.path.join(ckpt, state["vecnorm"]), venv)
        model = SAC.load(os.path.join(ckpt, state["model"]), env=venv, device="cpu")
        model.load_replay_buffer(os.path.join(ckpt, state["buffer"]))
        print(f"sb3-sac: resuming at {done}/{steps} steps from '{ckpt}'", file=sys.stderr, flush=True)
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=gamma)
        model = SAC("MlpPolicy", venv, gamma=gamma, batch_size=settings["batch"],
                    learning_starts=settings["learning_starts"], buffer_size=settings["buffer"],
                    learning_rate=settings["lr"], tau=settings["tau"], train_freq=1, gradient_steps=1,
                    policy_kwargs={"net_arch": settings["net_arch"]}, seed=seed, verbose=0, device="cpu")
    venv.seed(seed + done)
    t0 = time.perf_counter()

    def save(step_count):
        os.makedirs(ckpt, exist_ok=True)
        names = {"model": f"model-{step_count}.zip", "buffer": f"buffer-{step_count}.pkl",
                 "vecnorm": f"vecnorm-{step_count}.pkl"}
        model.save(os.path.join(ckpt, names["model"]))
        model.save_replay_buffer(os.path.join(ckpt, names["buffer"]))
        venv.save(os.path.join(ckpt, names["vecnorm"]))
        write_atomic(os.path.join(ckpt, "state.json"), json.dumps(
            {"settings": settings, "steps_done": step_count,
             "train_wall_time_s": wall + time.perf_counter() - t0, **names}, indent=2))
        for name in os.listdir(ckpt):
            if name != "state.json" and name not in names.values():
                os.unlink(os.path.join(ckpt, name))

    if done < steps:
        model.learn(total_timesteps=steps - done, progress_bar=False, reset_num_timesteps=not state,
                    callback=_Progress(steps, done, save))
    wall += time.perf_counter() - t0
    venv.training = False

    def predict(obs):
        return model.predict(venv.normalize_obs(obs[None]), deterministic=True)[0][0]

    return {"train_wall_time_s": wall, "train_env_steps": steps, "teacher_queries": 0}, predict, settings


def _load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        return None


def _Progress(total, start, save):
    """Prints progress every minute and calls save(steps done) every CHECKPOINT_STEPS."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0, self.last = time.perf_counter(), 0.0

        def _on_step(self):
            now = time.perf_counter()
            done = self.num_timesteps  # a loaded model keeps its count
            if done % CHECKPOINT_STEPS == 0 and done < total:
                save(done)
            if now - self.last > 60:
                self.last = now
                rate = (done - start) / max(1e-9, now - self.t0)
                print(f"sb3-sac: {done}/{total} steps, {rate:.0f} steps/s, "
                      f"{(total - done) / max(rate, 1e-9) / 60:.0f} min to go", file=sys.stderr, flush=True)
            return True

    return Progress()


def run(method, task, seed, out, build, steps=0):
    import torch
    torch.set_num_threads(1)
    final_path = os.path.join(out, "final.json")
    if os.path.exists(final_path):
        raise SystemExit(f"error: '{final_path}' exists (a finished run; remove the folder to run it again)")
    os.makedirs(out, exist_ok=True)
    import imitation
    import stable_baselines3
    versions = {"imitation": imitation.__version__, "stable_baselines3": stable_baselines3.__version__,
                "torch": torch.__version__, "gymnasium": __import__("gymnasium").__version__}
    if method == "sb3-sac":
        train, predict, settings = run_sac(task, seed, build, steps, out)
    else:
        train, predict, settings = run_imitation(method, task, seed, build)
    config = {"method": method, "task": task, "seed": seed, "versions": versions, **settings}
    write_atomic(os.path.join(out, "config.json"), json.dumps(config, indent=2))
    t0 = time.perf_counter()
    test = evaluate(predict, task, build)
    final = {"method": method, "task": task, "seed": seed, **test, **train,
             "train_steps_per_s": train["train_env_steps"] / max(train["train_wall_time_s"], 1e-9),
             "eval_wall_time_s": time.perf_counter() - t0}
    write_atomic(final_path, json.dumps(final, indent=2))
    shutil.rmtree(os.path.join(out, "checkpoint"), ignore_errors=True)  # SAC's: a finished run needs none
    print(f"{task} {method} seed={seed} success={final['success_rate']:.2f} "
          f"exploration={final['exploration_level']} queries={final['teacher_queries']} "
          f"train={final['train_wall_time_s'] / 60:.1f} min")
    return final


def sweep(args):
    jobs = []
    for method in args.methods:
        for task in args.tasks:
            for seed in args.seeds:
                out = os.path.join(args.root, f"{task}__{method}__{seed}")
                if not os.path.exists(os.path.join(out, "final.json")):
                    jobs.append((method, task, seed, out))
    print(f"{len(jobs)} peer runs to do", flush=True)
    running = []
    while jobs or running:
        while jobs and len(running) < args.jobs:
            method, task, seed, out = jobs.pop(0)
            os.makedirs(out, exist_ok=True)
            log = open(os.path.join(out, "log.txt"), "a")  # a resumed run adds to it
            cmd = [sys.executable, "-m", "critiq_retry.peers.on_tasks", "run", "--method", method, "--task", task,
                   "--seed", str(seed), "--out", out, "--build", args.build]
            running.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                             env=dict(os.environ, OMP_NUM_THREADS="1")), out, log))
        time.sleep(1)
        for item in list(running):
            proc, out, log = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                print(f"{out}: {'done' if proc.returncode == 0 else f'failed (exit {proc.returncode}, see log.txt)'}",
                      flush=True)


def table(args):
    from critiq_retry.report import ci95, show

    def load(folder):
        path = os.path.join(folder, "final.json")
        return json.load(open(path)) if os.path.exists(path) else None

    lines = ["| task | method | seeds | success (mean ± 95% CI) | per seed | exploration level | teacher queries "
             "| train wall time (min) | env steps/s in training |", "|---|---|---|---|---|---|---|---|---|"]
    for task in PEER_TASKS:
        for peer in PEER_METHODS:
            for name, root in ((OURS[peer], args.ours), (peer, args.root)):
                runs = [r for r in (load(os.path.join(root, f"{task}__{name}__{s}")) for s in args.seeds) if r]
                if not runs:
                    lines.append(f"| {task} | {name} | 0 | not run | | | | | |")
                    continue
                success = [r["success_rate"] for r in runs]
                mean, half = ci95(success)
                expl = [r["exploration_level"] for r in runs]
                queries = [r.get("teacher_queries") or 0 for r in runs]
                wall = [r["train_wall_time_s"] / 60 for r in runs]
                rate = [r["train_env_steps"] / r["train_wall_time_s"] for r in runs]
                lines.append(f"| {task} | {name} | {len(runs)} | {show(mean, half)} | "
                             f"{', '.join(f'{s:.2f}' for s in success)} | {min(expl)}-{max(expl)} | "
                             f"{f'{np.mean(queries):.0f}' if any(queries) else '-'} | {np.mean(wall):.1f} | "
                             f"{np.mean(rate):.0f} |")
    text = "\n".join(lines) + "\n"
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text, end="")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="critiq-peers", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one peer run")
    r.add_argument("--method", choices=PEER_METHODS, required=True)
    r.add_argument("--task", choices=PEER_TASKS, required=True)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", required=True)
    r.add_argument("--steps", type=int, default=0, help="sb3-sac: env steps (0: our SAC's budget for the task)")
    s = sub.add_parser("sweep", help="every run of methods x tasks x seeds not yet finished")
    t = sub.add_parser("table", help="the peers beside our runs, as a Markdown table")
    for p in (s, t):
        p.add_argument("--root", default=os.path.join(ROOT, "results", "peers"))
        p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    s.add_argument("--methods", nargs="+", choices=PEER_METHODS, default=list(PEER_METHODS))
    s.add_argument("--tasks", nargs="+", choices=PEER_TASKS, default=list(PEER_TASKS))
    s.add_argument("--jobs", type=int, default=1, help="runs at a time (one thread each)")
    t.add_argument("--ours", default=os.path.join(ROOT, "results", "paper"))
    t.add_argument("--out", default=None, help="also write the table to this file")
    for p in (r, s):
        p.add_argument("--build", default=build_dir())
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.method, args.task, args.seed, args.out, args.build, args.steps)
    elif args.cmd == "sweep":
        sweep(args)
    else:
        table(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
