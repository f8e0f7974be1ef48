"""The experiment runner's Ray backend: experiment.py's runs on a Ray cluster (`critiq-sweep EXPERIMENT --backend ray [--address ADDR]`).

Each run is a Ray task that asks for the CPUs its --threads gives and runs the same binary on a
worker, in the same run folder: the build and the folders must be at the same path on every
node (a shared file system), and each node's Ray must run from an environment with this package
installed (the repository's .venv: `.venv/bin/ray start ...`), since a task imports it (this
module and runs.py, nothing else of ours). A task decides when it starts what to run
(runs.launch_command: skip a finished folder, resume from a checkpoint, restart one that has
none), so a task Ray retries after its worker or node died resumes. On a worker:

- the trainer ends with the task, gracefully: it gets SIGUSR1 when the worker process ends
  (PR_SET_PDEATHSIG), checkpoints and exits 75. Not SIGTERM: the kernel sends the parent-death
  signal again as each of the dying worker's threads exits, and a second SIGTERM ends a trainer
  at once, without its checkpoint; repeats of SIGUSR1 are ignored (stop_signal.h). It runs in a
  session of its own, so that Ray's clean-up of a dead worker's process group (which kills with
  SIGKILL) does not cut that short;
- before it starts, the task waits for the folder's lock (DIR/.lock, which every trainer holds
  while it runs), so a retried task never runs beside its predecessor's trainer;
- a trainer stopped by a signal (75) or killed (a negative status) is resumed or restarted in
  the same task, up to ATTEMPTS times; a run with stages (critiq+retry) runs them in turn.

The driver collects each task's status and log tail and draws the same progress bar as the
local backend from the runs' live.bin files.
"""
import os
import signal

from critiq_retry import runs

ATTEMPTS = 5    # processes per task: a preempted trainer is resumed this many times at most
RETRIES = 3     # times Ray reruns a task whose worker or node died


def _die_with_parent():
    """In the child, before exec: SIGUSR1 (a trainer's stop request) when the worker that started it ends."""
    import ctypes
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGUSR1)


def _wait_for_folder(folder):
    """Blocks until no process holds the folder's lock (a dying predecessor's checkpoint)."""
    import fcntl
    with open(os.path.join(folder, runs.LOCK), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        fcntl.flock(f, fcntl.LOCK_UN)


def run_task(name, folder, cmd):
    """One run on a worker: (status, log tail)."""
    os.makedirs(folder, exist_ok=True)
    training = runs.is_training(cmd)
    status, stage = 0, folder
    for _ in range(ATTEMPTS):
        for c in runs.stages_of(cmd) if training else []:
            os.makedirs(runs.command_folder(c, folder), exist_ok=True)
            _wait_for_folder(runs.command_folder(c, folder))
        job = runs.begin_job(folder, cmd)
        if job is None:
            return 0, ""
        c, stage = job
        status = runs.run_job(c, stage, start_new_session=True, preexec_fn=_die_with_parent)
        if status == 0 and training and runs.more_stages(folder, cmd):
            continue  # a head start's CritiQ stage has finished: its ReTRy stage next
        if status == 0 or not training or not (status == runs.STOPPED or status < 0):
            break
    return status, runs.log_tail(stage)


def run(todo, address, finish, tick, poll_s=0.5):
    """Runs the (name, folder, command) items as Ray tasks; finish(item, status, log tail) per
    item, tick(pending items, changed) after every wait."""
    import ray
    if not ray.is_initialized():
        extra = {} if address else {"include_dashboard": False}  # a new local cluster's settings
        ray.init(address=address, log_to_driver=False, **extra)
    pending = {}
    for item in todo:
        name, folder, cmd = item
        threads = int(cmd[cmd.index("--threads") + 1]) if "--threads" in cmd else 1
        task = ray.remote(num_cpus=threads, max_retries=RETRIES)(run_task)
        pending[task.remote(name, folder, cmd)] = item
    running = list(pending)
    while running:
        ready, running = ray.wait(running, num_returns=1, timeout=poll_s)
        for ref in ready:
            item = pending.pop(ref)
            try:
                status, tail = ray.get(ref)
            except ray.exceptions.RayError as e:  # its retries used up, or the cluster gone
                status, tail = -1, f"Ray: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
            finish(item, status, tail)
        tick(list(pending.values()), bool(ready))
