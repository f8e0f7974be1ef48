"""Reads a run's live.bin (cpp/learners/io/live_file.h) through numpy.memmap: no copy, no parsing.

    from critiq_retry import live
    r = live.read("results/paper/drawer__retry__0")   # None when there is no live file
    r.state, r.counters["env_steps"], r.columns, r.rows   # rows: (k, C) float64 view of the file
"""
import os

import numpy as np

MAGIC = b"CRQLIVE\x00"
HEADER_BYTES = 4096
COUNTERS = ("fraction", "env_steps", "teacher_env_steps", "updates", "episodes", "wall_time_s",
            "recent_return", "recent_success")
STATES = {0: "running", 1: "finished", 2: "stopped", 3: "failed"}
HEADER = np.dtype([("magic", "S8"), ("version", "<u4"), ("header_bytes", "<u4"), ("state", "<u4"),
                   ("columns", "<u4"), ("capacity", "<u8"), ("rows", "<u8"), ("seq", "<u8"),
                   ("counters", "<f8", (8,)), ("pid", "<u4"), ("pad", "V12"), ("names", "S32", (120,))])
assert HEADER.itemsize == 3968


class LiveFileError(ValueError):
    pass


class Live:
    """state: running, finished, stopped, failed, or died (running, but its process is gone);
    counters: dict; columns: names; rows: (k, C) float64 array mapped from the file (complete
    rows only: a write torn by a kill is not counted)."""

    def __init__(self, state, counters, columns, rows, pid):
        self.state, self.counters, self.columns, self.rows, self.pid = state, counters, columns, rows, pid

    def column(self, name):
        return self.rows[:, self.columns.index(name)]


def _alive(pid):
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def read(folder, retries=100):
    path = os.path.join(folder, "live.bin")
    if not os.path.exists(path):
        return None
    size = os.path.getsize(path)
    if size < HEADER_BYTES:
        raise LiveFileError(f"'{path}': {size} bytes, shorter than its header")
    mm = np.memmap(path, dtype=np.uint8, mode="r")
    h = mm[:HEADER.itemsize].view(HEADER)
    if h["magic"][0] != MAGIC.rstrip(b"\x00"):  # numpy drops the trailing NUL
        raise LiveFileError(f"'{path}': not a live file")
    if h["version"][0] != 1 or h["header_bytes"][0] != HEADER_BYTES:
        raise LiveFileError(f"'{path}': unsupported live file version {h['version'][0]}")
    ncol = int(h["columns"][0])
    if not 1 <= ncol <= 120:
        raise LiveFileError(f"'{path}': corrupt header ({ncol} columns)")
    for _ in range(retries):  # the writer's sequence is odd while it writes the counters
        seq = int(h["seq"][0])
        counters = h["counters"][0].copy()
        if seq % 2 == 0 and int(h["seq"][0]) == seq:
            break
    fits = (size - HEADER_BYTES) // (8 * ncol)
    rows = int(min(h["rows"][0], h["capacity"][0], fits))
    table = np.ndarray((rows, ncol), dtype="<f8", buffer=mm, offset=HEADER_BYTES)
    state = STATES.get(int(h["state"][0]), "unknown")
    pid = int(h["pid"][0])
    if state == "running" and not _alive(pid):
        state = "died"
    try:
        names = [n.decode() for n in h["names"][0][:ncol]]
    except UnicodeDecodeError:
        raise LiveFileError(f"'{path}': corrupt header (column names)") from None
    return Live(state, dict(zip(COUNTERS, counters.tolist())), names, table, pid)
