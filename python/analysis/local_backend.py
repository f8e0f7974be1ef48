"""Running commands as processes on this machine, a few at a time: the experiment runner's local
backend (run: (name, folder, command) jobs, as runs.py runs one), and the process pool under it
(run_parallel, for sweep.py's runs and robustness.py's evaluations too)."""
import sys
import time

from critiq_retry import runs


def run_parallel(todo, jobs, start, finish, tick=None, poll_s=0.2):
    """Runs the items of `todo` (in order) at most `jobs` at a time.

    start(item) returns a subprocess.Popen, or raises OSError when the process cannot start;
    finish(item, proc, error) is called as an item's process ends (proc.returncode set), or with
    proc None and the OSError when it never started; when it returns True the item starts again
    (its next stage), first; tick(running_items, changed) after every poll, changed when an item
    ended during it.
    """
    todo, running = list(todo), []
    while todo or running:
        while todo and len(running) < jobs:
            item = todo.pop(0)
            try:
                running.append((item, start(item)))
            except OSError as e:
                finish(item, None, e)
        time.sleep(poll_s)
        still = [(item, proc) for item, proc in running if proc.poll() is None]
        changed = len(still) != len(running)
        for item, proc in running:
            if proc.returncode is not None and finish(item, proc, None):
                todo.insert(0, item)
        running = still
        if tick:
            tick([item for item, _ in running], changed)


def run(todo, jobs, finish, tick, poll_s=0.5):
    """Runs the (name, folder, command) items as local processes, `jobs` at a time; finish(item,
    status, log tail) per item (status -1 when it could not start), tick(running items, changed)
    after every poll. A run with stages runs them in turn."""
    logs = {}

    def start(item):
        name, folder, cmd = item
        job = runs.begin_job(folder, cmd)
        cmd, stage = job or ([sys.executable, "-c", ""], folder)  # a finished run: a no-op in its place
        proc, log = runs.start_job(cmd, stage)
        logs[folder] = (log, stage)
        return proc

    def finish_local(item, proc, error):
        folder, stage = item[1], item[1]
        if folder in logs:
            log, stage = logs.pop(folder)
            log.close()
        if error is None and proc.returncode == 0 and runs.more_stages(folder, item[2]):
            return True  # its next stage: start the item again
        finish(item, proc.returncode if error is None else -1, runs.log_tail(stage) if error is None else str(error))

    run_parallel(todo, jobs, start, finish_local, tick, poll_s=poll_s)
