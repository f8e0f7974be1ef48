"""The tasks as Gymnasium environments, stepped by build/env_server through a shared-memory file
(cpp/learners/serve/env_channel.h): no bindings, no copies but the ones Gymnasium's API asks for.

    import gymnasium as gym
    import critiq_retry.envs                      # registers critiq/DrawerSearch-v0, ...
    env = gym.make("critiq/DrawerSearch-v0", options=3)
    obs, info = env.reset(seed=12345)             # episode i of `evaluate --seed 12345` next
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    env.unwrapped.expert_action()                 # the scripted teacher's action, this state
    snap = env.unwrapped.save(); env.unwrapped.restore(snap)   # bytes: the whole episode state

The observation is the student's view (a Box): what a deployable policy may read. The teacher's
view, the hidden context, the tried flags and the step's events are in `info` ("teacher_obs",
"context", "tried", "steps", "success", "failure", "diverged", "collision"), so that a learner
cannot read privileged values by accident, as it could from a Dict observation.

Seeds: reset(seed=S) makes the following episodes those `evaluate --seed S` runs (episode k uses
EpisodeSeed(S, k)), the same numbers bit for bit; options={"context": c} fixes the hidden context
and options={"episode_seed": s} gives an episode's own seed. `SearchVectorEnv` runs N
environments in one server (its threads step them side by side; env i takes seed S + i).
"""
import ctypes
import itertools
import mmap
import os
import subprocess
import tempfile
import time
import weakref

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from critiq_retry import build_dir

CHANNEL_MAGIC = b"CRQENV\x00\x00"
CHANNEL_VERSION = 1
CHANNEL_HEADER_BYTES = 4096
# Commands (env_channel.h's Command).
RESET, STEP, EXPERT, SAVE, RESTORE, CLOSE = 1, 2, 3, 4, 5, 6
# The arrays, in the order of the header's offset table (env_channel.h's Array).
ARRAYS = ("mask", "seed", "episode", "context", "seed_mode", "action", "student", "teacher", "reward",
          "flags", "steps", "tried", "snapshot")
_STATUS_BAD_VALUE = 2  # env_channel.h's kStatusBadValue (1: refused)
FLAGS = ("success", "failure", "diverged", "truncated", "collision", "done")
# Gymnasium ids: critiq/<name>-v0.
TASK_IDS = {"drawer": "DrawerSearch", "push": "PushBlockSearch", "nav": "NavigationSearch", "coin": "CoinSearch"}

_SYS_FUTEX = 202  # x86-64
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1
_libc = ctypes.CDLL(None, use_errno=True)
_syscall = _libc.syscall
_syscall.restype = ctypes.c_long
_syscall.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_int, ctypes.c_uint, ctypes.c_void_p,
                     ctypes.c_void_p, ctypes.c_int]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class EnvServerError(RuntimeError):
    """The server refused a command (the message is its own) or could not start."""


class EnvServerValueError(EnvServerError, ValueError):
    """The server refused a bad value: a non-finite action, a context out of range, a snapshot
    of another task (nothing changed)."""


class EnvServerDied(EnvServerError):
    """The server's process is gone."""


class ChannelVersionError(EnvServerError):
    """The file is not an environment channel this client reads (magic or layout version)."""


def _shm_dir():
    return "/dev/shm" if os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


_names = itertools.count()


class Channel:
    """The client's side of one server's file: its header's dims and every array as a numpy view
    of the mapping. `call(command)` runs a command on the masked environments and waits for it."""

    def __init__(self, path, proc=None, spin_us=50):
        self.path, self.proc, self.spin_s = path, proc, spin_us * 1e-6
        with open(path, "r+b") as f:
            size = os.fstat(f.fileno()).st_size
            if size < CHANNEL_HEADER_BYTES:
                raise ChannelVersionError(f"'{path}': {size} bytes, shorter than its header")
            self._mm = mmap.mmap(f.fileno(), size)
        head = bytes(self._mm[:CHANNEL_HEADER_BYTES])
        if head[:8] != CHANNEL_MAGIC:
            raise ChannelVersionError(f"'{path}': not an environment channel (magic {head[:8]!r})")
        u32 = np.frombuffer(head, dtype="<u4", count=16, offset=8)
        if u32[0] != CHANNEL_VERSION or u32[1] != CHANNEL_HEADER_BYTES:
            raise ChannelVersionError(f"'{path}': layout version {u32[0]}, this client reads version {CHANNEL_VERSION} "
                                      "(rebuild env_server or update the package)")
        (self.num_envs, self.action_dim, self.student_dim, self.teacher_dim, self.options, self.horizon,
         self.snapshot_bytes, self.pid) = (int(v) for v in u32[2:10])
        self.eval_horizon, self.threads = int(u32[14]), int(u32[15])
        try:
            self.task = head[80:112].split(b"\x00")[0].decode()
        except UnicodeDecodeError:
            raise ChannelVersionError(f"'{path}': corrupt header (task name)") from None
        offsets = np.frombuffer(head, dtype="<u8", count=len(ARRAYS), offset=112)
        if int(np.frombuffer(head, dtype="<u8", count=1, offset=72)[0]) != size:
            raise ChannelVersionError(f"'{path}': its header's size is not the file's")
        n = self.num_envs
        shapes = {"mask": (n,), "seed": (n,), "episode": (n,), "context": (n,), "seed_mode": (n,),
                  "action": (n, self.action_dim), "student": (n, self.student_dim),
                  "teacher": (n, self.teacher_dim), "reward": (n,), "flags": (n, len(FLAGS) + 2),
                  "steps": (n,), "tried": (n, self.options), "snapshot": (n, self.snapshot_bytes)}
        dtypes = {"mask": np.uint8, "seed": np.uint64, "episode": np.int32, "context": np.int32,
                  "seed_mode": np.uint8, "action": np.float32, "student": np.float32, "teacher": np.float32,
                  "reward": np.float64, "flags": np.uint8, "steps": np.int32, "tried": np.uint8,
                  "snapshot": np.uint8}
        for name, offset in zip(ARRAYS, offsets):
            shape, dtype = shapes[name], np.dtype(dtypes[name])
            count = int(np.prod(shape))
            if int(offset) + count * dtype.itemsize > size:
                raise ChannelVersionError(f"'{path}': array {name} lies past the file's end")
            setattr(self, name, np.frombuffer(self._mm, dtype=dtype, count=count, offset=int(offset)).reshape(shape))
        self._request = ctypes.c_uint32.from_buffer(self._mm, 48)
        self._response = ctypes.c_uint32.from_buffer(self._mm, 52)
        self._command = ctypes.c_uint32.from_buffer(self._mm, 56)
        self._status = ctypes.c_uint32.from_buffer(self._mm, 60)
        base = ctypes.addressof(ctypes.c_char.from_buffer(self._mm))
        self._request_addr, self._response_addr = base + 48, base + 52
        self._timeout = _Timespec(0, 100_000_000)
        self._timeout_ref = ctypes.byref(self._timeout)

    def busy(self):
        """(seconds the server has spent running commands, commands answered)."""
        v = np.frombuffer(self._mm, dtype="<u8", count=2, offset=240)
        return float(v[0]) * 1e-9, int(v[1])

    def error(self):
        raw = bytes(self._mm[256:512])
        return raw.split(b"\x00")[0].decode(errors="replace")

    def call(self, command):
        """Runs `command` on the environments whose mask is set; raises EnvServerError with the
        server's message when it refuses (nothing changed then), EnvServerDied when it is gone."""
        if self.proc is not None and self.proc.returncode is not None:
            raise EnvServerDied(f"env_server exited with code {self.proc.returncode}{_tail(self.proc)}")
        self._command.value = command
        r = (self._request.value + 1) & 0xFFFFFFFF
        self._request.value = r
        _syscall(_SYS_FUTEX, self._request_addr, _FUTEX_WAKE, 1, None, None, 0)
        response = self._response
        if response.value != r:
            until = time.perf_counter() + self.spin_s
            while response.value != r and time.perf_counter() < until:
                pass
            while True:
                seen = response.value
                if seen == r:
                    break
                _syscall(_SYS_FUTEX, self._response_addr, _FUTEX_WAIT, seen, self._timeout_ref, None, 0)
                if response.value != r and self.proc is not None and self.proc.poll() is not None:
                    raise EnvServerDied(f"env_server exited with code {self.proc.returncode} while answering "
                                        f"a command{_tail(self.proc)}")
        status = self._status.value
        if status:
            raise (EnvServerValueError if status == _STATUS_BAD_VALUE else EnvServerError)(self.error())

    def close(self):
        for name in ARRAYS:
            setattr(self, name, None)
        self._request = self._response = self._command = self._status = None
        try:
            self._mm.close()
        except BufferError:  # a caller still holds a view; the mapping goes with it
            pass


def _tail(proc):
    """The last line the server wrote to stderr, as ': <line>' (or '')."""
    f = getattr(proc, "_critiq_stderr", None)
    if f is None:
        return ""
    try:
        f.seek(0)
        lines = [l for l in f.read().decode(errors="replace").splitlines() if l.strip()]
    except (OSError, ValueError):
        return ""
    return f": {lines[-1]}" if lines else ""


def _shutdown(proc, path, channel):
    """Asks the server to close (else ends it) and removes its file."""
    try:
        if proc.poll() is None and channel is not None and channel._request is not None:
            channel.mask[:] = 0
            channel.call(CLOSE)
    except Exception:  # noqa: BLE001 - a server that will not close is ended below
        pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if channel is not None:
        channel.close()
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    f = getattr(proc, "_critiq_stderr", None)
    if f is not None:
        f.close()


class EnvServer:
    """A running build/env_server and its channel: `num_envs` environments of `task`.
    Closed by close(), or when the object is collected (and the server exits by itself when this
    process goes). After a command, the client spins `spin_us` microseconds on the answer before it
    sleeps on its futex; the server spins `server_spin_us` on the next command (a client stepping
    in a loop sends it within that)."""

    def __init__(self, task, num_envs=1, options=0, horizon=0, threads=1, spin_us=50, build=None, models=None,
                 server_spin_us=50, teacher=None):
        binary = os.path.join(build or build_dir(), "env_server")
        if not os.path.isfile(binary):
            raise EnvServerError(f"{binary}: no such binary (build it with scripts/build.sh, or name the build "
                                 "folder with $CRITIQ_BUILD)")
        if isinstance(horizon, str):
            if horizon != "eval":
                raise ValueError(f"horizon must be a step count or 'eval', not {horizon!r}")
            horizon = -1  # env_server's evaluation horizon
        self.path = os.path.join(_shm_dir(), f"critiq-env-{os.getpid()}-{next(_names)}-{os.urandom(4).hex()}")
        cmd = [binary, "--task", str(task), "--file", self.path, "--num-envs", str(int(num_envs)),
               "--options", str(int(options)), "--threads", str(int(threads)), "--spin-us", str(int(server_spin_us))]
        if horizon != 0:
            cmd += ["--horizon", str(int(horizon))]
        if models:
            cmd += ["--models", str(models)]
        if teacher:
            cmd += ["--teacher", str(teacher)]  # a learned teacher's policy.bin as the expert
        stderr = tempfile.TemporaryFile()
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr)
        proc._critiq_stderr = stderr
        line = proc.stdout.readline().decode().strip()
        if line != f"ready {self.path}":
            proc.wait()
            stderr.seek(0)
            message = stderr.read().decode(errors="replace").strip().removeprefix("error: ")
            stderr.close()
            if os.path.exists(self.path):
                os.unlink(self.path)
            raise EnvServerError(f"env_server did not start: {message or line or 'no output'}")
        self.proc = proc
        self.channel = Channel(self.path, proc, spin_us)
        self._finalize = weakref.finalize(self, _shutdown, proc, self.path, self.channel)

    def close(self):
        self._finalize()


class SearchEnv(gym.Env):
    """One environment of `task` (drawer, push, nav, coin) with `options` hidden options (0: the
    task's default) and `horizon` steps before truncation (0: the task's training horizon, as our
    trainers use; "eval": the evaluation horizon, as evaluate uses). The client spins up to
    `spin_us` microseconds on each answer (about one env step: a wake-up from the futex costs
    15-30 us here) before it sleeps. `teacher`: a learned teacher's policy.bin as expert_action's
    teacher (default: the task's scripted controller)."""

    metadata = {"render_modes": []}

    def __init__(self, task="drawer", options=0, horizon=0, spin_us=300, build=None, models=None, teacher=None):
        self.server = EnvServer(task, 1, options, horizon, 1, spin_us, build, models, teacher=teacher)
        c = self._c = self.server.channel
        self.task, self.num_options, self.horizon = c.task, c.options, c.horizon
        self.observation_space = spaces.Box(-np.inf, np.inf, (c.student_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (c.action_dim,), np.float32)
        self.teacher_observation_space = spaces.Box(-np.inf, np.inf, (c.teacher_dim,), np.float32)
        c.mask[:] = 1
        self._base_seed, self._episode, self._done = None, 0, True

    def _info(self):
        c = self._c
        f = c.flags[0]
        return {"teacher_obs": c.teacher[0].copy(), "context": int(c.context[0]), "tried": c.tried[0].copy(),
                "steps": int(c.steps[0]), "success": bool(f[0]), "failure": bool(f[1]), "diverged": bool(f[2]),
                "collision": bool(f[4])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        c = self._c
        options = dict(options or {})
        if seed is not None:
            self._base_seed, self._episode = int(seed), 0
        elif self._base_seed is None:
            self._base_seed, self._episode = int(self.np_random.integers(0, 2**63)), 0
        context = options.pop("context", None)
        episode_seed = options.pop("episode_seed", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)} (expected context, episode_seed)")
        if context is not None and not (0 <= int(context) < max(self.num_options, 1)):
            raise ValueError(f"context must be in 0..{max(self.num_options, 1) - 1}, got {context}")
        c.context[0] = -1 if context is None else int(context)
        if episode_seed is None:
            c.seed[0], c.episode[0], c.seed_mode[0] = self._base_seed, self._episode, 1
            self._episode += 1
        else:
            c.seed[0], c.seed_mode[0] = int(episode_seed), 0
        c.call(RESET)
        self._done = False
        return c.student[0].copy(), self._info()

    def step(self, action):
        c = self._c
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if self._done:
            raise RuntimeError("step after the episode ended: call reset() first")
        c.action[0] = a
        c.call(STEP)  # a non-finite action: EnvServerValueError, and nothing stepped
        f = c.flags[0]
        self._done = bool(f[5])
        return (c.student[0].copy(), float(c.reward[0]), bool(f[0] or f[1]), bool(f[3]), self._info())

    def expert_action(self):
        """The scripted teacher's action for the current state (it reads the teacher's view)."""
        self._c.call(EXPERT)
        return self._c.action[0].copy()

    def save(self):
        """The whole episode state (simulator, context, flags, step count) as bytes."""
        self._c.call(SAVE)
        return self._c.snapshot[0].tobytes()

    def restore(self, snapshot):
        """Puts the episode back where save() was called; returns (observation, info)."""
        c = self._c
        if len(snapshot) != c.snapshot_bytes:
            raise ValueError(f"a snapshot of this task has {c.snapshot_bytes} bytes, got {len(snapshot)}")
        c.snapshot[0] = np.frombuffer(snapshot, dtype=np.uint8)
        c.call(RESTORE)
        self._done = bool(c.flags[0, 5])
        return c.student[0].copy(), self._info()

    def close(self):
        if getattr(self, "server", None) is not None:
            self.server.close()
            self.server = None


class SearchVectorEnv(gym.vector.VectorEnv):
    """`num_envs` environments of one task in one server, stepped side by side by `threads`
    threads (the numbers do not depend on the thread count). Gymnasium 1.x's vector API, with
    next-step autoreset: after an episode ends, the next step() resets that environment (reward 0,
    neither terminated nor truncated). `info` holds the same keys as SearchEnv's, as arrays. The
    client spins only `spin_us` on an answer: the server's threads need the cores."""

    metadata = {"autoreset_mode": getattr(getattr(gym.vector, "AutoresetMode", None), "NEXT_STEP", "next_step")}

    def __init__(self, task="drawer", num_envs=8, threads=2, options=0, horizon=0, spin_us=50, build=None,
                 models=None, teacher=None):
        self.server = EnvServer(task, num_envs, options, horizon, threads, spin_us, build, models, teacher=teacher)
        c = self._c = self.server.channel
        self.num_envs = num_envs
        self.task, self.num_options, self.horizon = c.task, c.options, c.horizon
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (c.student_dim,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (c.action_dim,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._base_seeds = np.zeros(num_envs, dtype=np.uint64)
        self._episodes = np.zeros(num_envs, dtype=np.int64)
        self._seeded = False
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._every = np.ones(num_envs, dtype=bool)

    def _info(self, f=None):
        """The info dict; f: the flags as bools, when the caller has them already."""
        c = self._c
        f = c.flags.astype(bool) if f is None else f
        info = {"teacher_obs": c.teacher.copy(), "context": c.context.copy(), "tried": c.tried.copy(),
                "steps": c.steps.copy(), "success": f[:, 0], "failure": f[:, 1], "diverged": f[:, 2],
                "collision": f[:, 4]}
        for key in list(info):
            info["_" + key] = self._every
        return info

    def _next_episode(self, envs):
        """Writes the reset arguments of these environments' next episodes."""
        c = self._c
        c.context[envs] = -1
        c.seed[envs] = self._base_seeds[envs]
        c.episode[envs] = self._episodes[envs]
        c.seed_mode[envs] = 1
        self._episodes[envs] += 1

    def reset(self, *, seed=None, options=None):
        if options:
            raise ValueError("SearchVectorEnv.reset takes no options")
        if seed is not None or not self._seeded:
            if seed is None:
                seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))
            seeds = seed if isinstance(seed, (list, tuple, np.ndarray)) else [int(seed) + i for i in range(self.num_envs)]
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
            self._base_seeds[:] = [int(s) for s in seeds]
            self._episodes[:] = 0
            self._seeded = True
        every = np.arange(self.num_envs)
        self._next_episode(every)
        self._c.mask[:] = 1
        self._c.call(RESET)
        self._needs_reset[:] = False
        return self._c.student.copy(), self._info()

    def step(self, actions):
        c = self._c
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {a.shape}")
        needs = self._needs_reset
        c.action[:] = a
        if needs.any():  # one round trip: mask 2 resets an environment instead of stepping it
            resetting = np.flatnonzero(needs)
            self._next_episode(resetting)
            c.mask[:] = np.where(needs, 2, 1)
        else:
            resetting = None
            c.mask[:] = 1
        try:
            c.call(STEP)
        except EnvServerError:
            if resetting is not None:
                self._episodes[resetting] -= 1
            raise
        f = c.flags.astype(bool)
        reward = c.reward.copy()
        terminated, truncated = f[:, 0] | f[:, 1], f[:, 3].copy()
        if resetting is not None:
            reward[resetting] = 0.0
            terminated[resetting] = truncated[resetting] = False
        self._needs_reset = terminated | truncated
        return c.student.copy(), reward, terminated, truncated, self._info(f)

    def expert_actions(self):
        """The scripted teacher's action for each environment's current state, (num_envs, A)."""
        self._c.mask[:] = 1
        self._c.call(EXPERT)
        return self._c.action.copy()

    def close_extras(self, **kwargs):
        if getattr(self, "server", None) is not None:
            self.server.close()
            self.server = None

    def close(self, **kwargs):
        self.close_extras()


def register():
    """Registers critiq/<Task>-v0 for each task (options, horizon, ... as keywords of make)."""
    fields = getattr(gym.envs.registration.EnvSpec, "__dataclass_fields__", {})
    for task, name in TASK_IDS.items():
        env_id = f"critiq/{name}-v0"
        if env_id in gym.envs.registry:
            continue
        extra = {"vector_entry_point": "critiq_retry.envs:SearchVectorEnv"} if "vector_entry_point" in fields else {}
        gym.register(id=env_id, entry_point="critiq_retry.envs:SearchEnv", kwargs={"task": task}, **extra)


register()
