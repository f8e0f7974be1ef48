"""The runners' progress bar (sweep.py's runs, experiment.py's on either backend), from each
running run's live.bin, else its progress.json."""
import json
import os
import sys
import time

from critiq_retry import live, runs


def read_fraction(folder):
    """The run's progress: its live.bin (updated every chunk of steps), else progress.json."""
    try:
        r = live.read(folder)
        if r is not None:
            return float(r.counters["fraction"])
    except (OSError, ValueError):
        pass
    try:
        with open(os.path.join(folder, runs.PROGRESS)) as f:
            return float(json.load(f).get("fraction", 0.0))
    except (OSError, ValueError, TypeError):
        return 0.0


_last_draw = [0.0]


def draw(done, total, fractions, failed, started, force=False):
    # A live bar on a terminal; into a log, a line every 30 s.
    tty = sys.stderr.isatty()
    if not tty and not force and time.time() - _last_draw[0] < 30:
        return
    _last_draw[0] = time.time()
    frac = (done + sum(fractions)) / max(total, 1)
    width = 30
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    elapsed = time.time() - started
    msg = (f"\r[{bar}] {100 * frac:5.1f}%  {done}/{total} runs done, {len(fractions)} running,"
           f" {failed} failed, {elapsed / 60:.1f} min")
    sys.stderr.write(msg if tty else msg[1:] + "\n")
    sys.stderr.flush()
