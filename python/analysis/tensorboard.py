"""Writes runs' scalars as TensorBoard event files, so that TensorBoard shows a run while it runs.

    critiq-tensorboard RUN_OR_SWEEP_DIR... [--logdir DIR] [--follow] [--interval 2]
    tensorboard --logdir DIR      (TensorBoard itself: the pip extra 'tensorboard', in .venv)

Every metrics.csv column is a tag at step = the row's env_steps: its rows come from live.bin
(exact, as the run appends them), or from metrics.csv where there is no live.bin. live.bin's
counters (updated every chunk of steps: recent return and success, updates, episodes, ...) are
tags live/<name> at the env steps they were read at, and final.json's test success and return
are tags test/success_rate and test/mean_return once the run has finished. Without --logdir the
events go into RUN/tensorboard/; with it into DIR/<run folder's name>/. A directory with neither
live.bin nor metrics.csv is searched one level down (a sweep or an experiment's results/<name>/).

Exporting again writes only what is new: the event file itself holds what was written (every
tag's points), and only the points after those are appended; when the run's rows no longer
begin with them (a run redone with --overwrite), the file is written anew. With --follow it
exports every --interval seconds until no run is running any more (live.bin says finished,
stopped or failed, or its process is gone), then once more, and exits; without it it exports
once.

No TensorFlow, no torch: an event file is TFRecord framing (length, masked CRC-32C) around Event
protocol buffers holding Summary simple_value scalars, written (and read back) here.
"""
import argparse
import csv
import glob
import json
import math
import os
import socket
import struct
import sys
import time

from critiq_retry import live

FILE_VERSION = b"brain.Event:2"
SUFFIX = ".critiq"  # the event files this tool writes (and may rewrite); others are left alone
STEP_COLUMN = "env_steps"
LIVE_PREFIX = "live/"
TEST_KEYS = ("success_rate", "mean_return")

# --- CRC-32C (Castagnoli), as TFRecord frames use it -------------------------------------------


def _crc_table():
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_CRC_TABLE = _crc_table()


def crc32c(data):
    c = 0xFFFFFFFF
    for b in data:
        c = _CRC_TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc(data):
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def record(data):
    """One TFRecord: length, its masked CRC, the data, its masked CRC."""
    n = struct.pack("<Q", len(data))
    return n + struct.pack("<I", masked_crc(n)) + data + struct.pack("<I", masked_crc(data))


# --- Event protocol buffers (tensorflow/core/util/event.proto, summary.proto) ------------------


def _varint(n):
    n &= (1 << 64) - 1  # int64 as protobuf encodes it (a negative one in ten bytes)
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _bytes_field(number, payload):
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def event(wall_time, step, scalars=(), file_version=None):
    """An Event: wall_time (1, double), step (2, int64), file_version (3) or a Summary (5) of
    Values with tag (1) and simple_value (2, float)."""
    msg = b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(int(step))
    if file_version is not None:
        msg += _bytes_field(3, file_version)
    if scalars:
        values = b"".join(_bytes_field(1, _bytes_field(1, tag.encode()) + b"\x15" + struct.pack("<f", v))
                          for tag, v in scalars)
        msg += _bytes_field(5, values)
    return msg


def _fields(buf):
    """(field number, wire type, value) of a protobuf message; raises ValueError when malformed."""
    i = 0
    while i < len(buf):
        key, i = _read_varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _read_varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _read_varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        if i > len(buf):
            raise ValueError("truncated field")
        yield number, wire, value


def _read_varint(buf, i):
    n = shift = 0
    while True:
        if i >= len(buf):
            raise ValueError("truncated varint")
        b = buf[i]
        i += 1
        n |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return n, i


def decode_event(data):
    """(wall_time, step, [(tag, value)]) of an Event's scalars."""
    wall, step, scalars = 0.0, 0, []
    for number, wire, value in _fields(data):
        if number == 1 and wire == 1:
            wall = struct.unpack("<d", value)[0]
        elif number == 2 and wire == 0:
            step = value - (1 << 64) if value >= 1 << 63 else value
        elif number == 5 and wire == 2:
            for n, w, v in _fields(value):
                if n != 1 or w != 2:
                    continue
                tag, simple = None, None
                for n2, w2, v2 in _fields(v):
                    if n2 == 1 and w2 == 2:
                        tag = v2.decode()
                    elif n2 == 2 and w2 == 5:
                        simple = struct.unpack("<f", v2)[0]
                if tag is not None and simple is not None:
                    scalars.append((tag, simple))
    return wall, step, scalars


def read_events(path):
    """([(wall_time, step, scalars)], bytes of the complete records): an event file's events up
    to its first incomplete or damaged record (a write cut short)."""
    with open(path, "rb") as f:
        data = f.read()
    events, i = [], 0
    while i + 12 <= len(data):
        head = data[i:i + 8]
        if struct.unpack("<I", data[i + 8:i + 12])[0] != masked_crc(head):
            break
        n = struct.unpack("<Q", head)[0]
        end = i + 12 + n + 4
        if end > len(data):
            break
        body = data[i + 12:i + 12 + n]
        if struct.unpack("<I", data[end - 4:end])[0] != masked_crc(body):
            break
        try:
            events.append(decode_event(body))
        except (ValueError, UnicodeDecodeError):
            break
        i = end
    return events, i


# --- A run's scalars ---------------------------------------------------------------------------


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def read_csv(path):
    """(columns, rows) of metrics.csv's complete lines (a line being written is left out)."""
    try:
        with open(path, newline="") as f:
            text = f.read()
    except OSError:
        return None, []
    lines = text.split("\n")[:-1]  # the last piece is unfinished, or empty after the last newline
    parsed = list(csv.reader(lines))
    if not parsed:
        return None, []
    header, rows = parsed[0], []
    for fields in parsed[1:]:
        if len(fields) != len(header):
            break
        try:
            rows.append([float(x) for x in fields])
        except ValueError:
            break
    return header, rows


class RunState:
    """What a run folder holds now: state (running, finished, stopped, failed, died; 'starting'
    while its live.bin cannot be read, as while it is being made, or the folder has neither it nor
    a metrics.csv; 'done' for a folder with a metrics.csv and no live.bin), its row series
    {tag: [(row, step, value)]}, row wall times, live counters and where they were read."""

    def __init__(self, folder):
        self.folder, self.error = folder, None
        r = None
        try:
            r = live.read(folder)
        except (OSError, ValueError) as e:  # being created, or damaged: the CSV's rows if any
            self.error = str(e)
        columns, rows = read_csv(os.path.join(folder, "metrics.csv"))
        self.counters, self.state = None, None
        if r is not None:
            self.state, self.counters = r.state, r.counters
            if len(r.rows) >= len(rows):
                columns, rows = r.columns, r.rows.tolist()
        if self.state is None:
            self.state = "done" if columns is not None and self.error is None else "starting"
        self.final = None
        if self.state in ("finished", "done"):  # (a stopped or failed run's final.json is an earlier run's)
            try:
                with open(os.path.join(folder, "final.json")) as f:
                    self.final = json.load(f)
            except (OSError, ValueError):
                pass
        self.columns, self.rows = columns or [], rows
        try:  # the run's start: its config.json is written first (a resumed run keeps it)
            self.start = os.path.getmtime(os.path.join(folder, "config.json"))
        except OSError:
            self.start = time.time() - (self.counters or {}).get("wall_time_s", 0.0)

    def step_of(self, i):
        if STEP_COLUMN in self.columns:
            return int(round(self.rows[i][self.columns.index(STEP_COLUMN)]))
        return i + 1

    def wall_of(self, i):
        if "wall_time_s" in self.columns:
            return self.start + self.rows[i][self.columns.index("wall_time_s")]
        return self.start

    def series(self):
        """{tag: [(row, step, value)]}: the rows' columns, then final.json's test scalars."""
        out = {c: [] for c in self.columns if c != STEP_COLUMN}
        for i, row in enumerate(self.rows):
            step = self.step_of(i)
            for c, v in zip(self.columns, row):
                if c != STEP_COLUMN and math.isfinite(v):
                    out[c].append((i, step, f32(v)))
        if self.final is not None:
            step = self.final.get("train_env_steps", self.step_of(len(self.rows) - 1) if self.rows else 0)
            for k in TEST_KEYS:
                v = self.final.get(k)
                if isinstance(v, (int, float)) and math.isfinite(v):
                    out["test/" + k] = [(len(self.rows), int(step), f32(float(v)))]
        return {t: s for t, s in out.items() if s}


# --- Export ------------------------------------------------------------------------------------


def begins(points, written):
    """Whether a tag's points [(row, step, value)] begin with the written [(step, value)]: the
    same steps, the same values to metrics.csv's printing (a resumed run's rows come from its
    CSV until its new live.bin has them, exactly)."""
    return len(points) >= len(written) and all(
        s == ws and abs(v - wv) <= 1e-3 + 1e-4 * abs(wv) for (_, s, v), (ws, wv) in zip(points, written))


def event_files(out):
    return sorted(glob.glob(os.path.join(out, "events.out.tfevents.*" + SUFFIX)))


def written_points(path, cache=None):
    """({tag: [(step, value)]}, bytes of complete records) of an event file; `cache` (a dict kept
    between calls) skips reading again a file that is as this process last left it."""
    size = os.path.getsize(path)
    if cache is not None and path in cache and cache[path][0] == size:
        return cache[path][1], size
    events, good = read_events(path)
    written = {}
    for _, step, scalars in events:
        for tag, v in scalars:
            written.setdefault(tag, []).append((step, v))
    return written, good


def export(run, out, cache=None):
    """Brings out/'s event file up to date with the run; returns (RunState, points written now).
    `cache`: a dict kept between calls of one process (--follow), so that each call need not read
    the whole event file again."""
    r = RunState(run)
    series = r.series()
    files = event_files(out)
    path, written, good = (files[-1], {}, 0) if files else (None, {}, 0)
    if path is not None:
        written, good = written_points(path, cache)
    # What the file holds must begin what the run holds now (a counter tag only needs to be behind).
    same = all(tag in series and begins(series[tag], points)
               for tag, points in written.items() if not tag.startswith(LIVE_PREFIX))
    if path is not None and (not same or len(files) > 1):
        for f in files:
            os.remove(f)
        path, written, good = None, {}, 0
    rows = {}  # row -> (step, [(tag, value)]): the points after those written
    for tag, points in series.items():
        for i, step, v in points[len(written.get(tag, [])):]:
            rows.setdefault(i, (step, []))[1].append((tag, v))
    events = []  # (wall time, step, scalars)
    for i in sorted(rows):
        wall = r.wall_of(i) if i < len(r.rows) else r.start + float((r.final or {}).get("train_wall_time_s", 0.0))
        events.append((wall, rows[i][0], rows[i][1]))
    if r.counters is not None:
        step = int(r.counters["env_steps"])
        if step > max((s for s, _ in written.get(LIVE_PREFIX + "env_steps", [])), default=-1):
            events.append((r.start + r.counters["wall_time_s"], step,
                           [(LIVE_PREFIX + k, f32(float(v))) for k, v in r.counters.items() if math.isfinite(v)]))
    records = [record(event(wall, step, scalars)) for wall, step, scalars in events]
    if path is None:
        os.makedirs(out, exist_ok=True)
        path = os.path.join(out, f"events.out.tfevents.{time.time():.6f}.{socket.gethostname()}{SUFFIX}")
        records.insert(0, record(event(time.time(), 0, file_version=FILE_VERSION)))
    if records:
        with open(path, "r+b" if os.path.exists(path) else "wb") as f:
            f.truncate(good)  # a record cut short by a killed export goes
            f.seek(good)
            f.write(b"".join(records))
    if cache is not None:
        for _, step, scalars in events:
            for tag, v in scalars:
                written.setdefault(tag, []).append((step, v))
        cache.clear()
        cache[path] = (os.path.getsize(path), written)
    return r, sum(len(scalars) for _, _, scalars in events)


def runs_in(paths):
    """Run folders (with a live.bin or metrics.csv) among the paths and one level below them."""
    found = []
    for p in paths:
        if is_run(p):
            found.append(p)
        elif os.path.isdir(p):
            found += sorted(os.path.join(p, d) for d in os.listdir(p) if is_run(os.path.join(p, d)))
    return found


def is_run(p):
    return os.path.isfile(os.path.join(p, "live.bin")) or os.path.isfile(os.path.join(p, "metrics.csv"))


def out_dirs(runs, logdir):
    """Each run's event folder: RUN/tensorboard, or LOGDIR/<name> (parent__name where names clash)."""
    if logdir is None:
        return {run: os.path.join(run, "tensorboard") for run in runs}
    names = [os.path.basename(os.path.normpath(r)) for r in runs]
    out = {}
    for run, name in zip(runs, names):
        if names.count(name) > 1:
            parent = os.path.basename(os.path.dirname(os.path.abspath(run)))
            name = f"{parent}__{name}"
        out[run] = os.path.join(logdir, name)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="run folders, or folders of them (a sweep)")
    p.add_argument("--logdir", help="write DIR/<run name>/ (default: each RUN/tensorboard/)")
    p.add_argument("--follow", action="store_true",
                   help="keep exporting while the runs run; exit once none is running")
    p.add_argument("--interval", type=float, default=2.0, help="with --follow: seconds between exports")
    args = p.parse_args(argv)
    if args.interval <= 0:
        p.error("--interval must be > 0")
    if not args.follow:
        missing = [d for d in args.dirs if not runs_in([d])]
        if missing:
            p.error("no run (live.bin or metrics.csv) in " + ", ".join(missing))
    totals, states, caches = {}, {}, {}
    try:
        while True:
            runs = runs_in(args.dirs)
            outs = out_dirs(runs, args.logdir)
            waiting = [d for d in args.dirs if not runs_in([d])]  # --follow: a run not started yet
            for run in runs:
                try:
                    r, n = export(run, outs[run], caches.setdefault(run, {}))
                except OSError as e:
                    sys.stderr.write(f"tensorboard: {run}: {e}\n")
                    states[run] = "error"
                    continue
                totals[run] = totals.get(run, 0) + n
                states[run] = r.state
                if r.error and not args.follow:
                    sys.stderr.write(f"tensorboard: {run}: {r.error} (metrics.csv's rows only)\n")
            if not args.follow or (runs and not waiting and not any(states.get(run) in ("running", "starting")
                                                                    for run in runs)):
                if args.follow:  # a last look: the rows and final.json written as it ended
                    for run in runs:
                        totals[run] = totals.get(run, 0) + export(run, outs[run], caches.get(run))[1]
                break
            time.sleep(args.interval)
    except KeyboardInterrupt:
        sys.stderr.write("\ntensorboard: interrupted\n")
        return 130
    for run in runs:
        print(f"tensorboard: {run} ({states.get(run)}): {totals.get(run, 0)} new points -> {outs[run]}")
    if runs:
        view = args.logdir or (runs[0] if len(runs) == 1 else os.path.commonpath([os.path.abspath(r) for r in runs]))
        print(f"tensorboard: view with `tensorboard --logdir {view}`")
    return 1 if "error" in states.values() else 0


if __name__ == "__main__":
    sys.exit(main())
