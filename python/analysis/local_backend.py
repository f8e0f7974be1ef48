"""Running commands as processes, a few at a time (sweep.py's runs, robustness.py's evaluations)."""
import time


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
