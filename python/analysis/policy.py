"""A numpy reader of policy.bin (student.h: magic CRQPOL, version 3, task, head, view, memory,
options, the observation normaliser, with memory gru the GRU format of gru.h, then the MLP file
format of mlp.h) and its forward pass, so that Python gets the C++ student's actions without the
binaries (a GRU student's step by step, its state zeroed at each episode's start).

    critiq-policy RUN/policy.bin [TRACE_DIR]

prints the network; with a trace folder (`build/evaluate --policy RUN/policy.bin --trace DIR`)
it also prints the largest difference between its actions and the C++ ones on that trace.
"""
import argparse
import struct
import sys

import numpy as np

POLICY_MAGIC = b"CRQPOL\x00\x01"
MLP_MAGIC = b"CRQMLP\x00\x01"
ACTIVATIONS = {0: "none", 1: "relu", 2: "tanh"}
HEADS = {0: "direct", 1: "tanh_gaussian"}
VIEWS = {0: "student", 1: "teacher"}  # the observation the network reads (env.h View)
MEMORIES = {0: "flags", 1: "gru", 2: "none"}  # what a student remembers (student.h Memory)
GRU_MAGIC = b"CRQGRU\x00\x01"


class PolicyFileError(ValueError):
    pass


class _Reader:
    def __init__(self, data, path):
        self.data, self.pos, self.path = data, 0, path

    def take(self, n):
        if self.pos + n > len(self.data):
            raise PolicyFileError(f"'{self.path}': truncated policy file")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u32(self):
        return struct.unpack("<I", self.take(4))[0]

    def i32(self):
        return struct.unpack("<i", self.take(4))[0]

    def u64(self):
        return struct.unpack("<Q", self.take(8))[0]

    def f32(self, n):
        return np.frombuffer(self.take(4 * n), dtype="<f4").copy()


class Policy:
    """A trained network: task, head, view ("student", or "teacher" for a learned teacher),
    memory ("flags", "gru": a GRU over the features first, "none"), num_options, mean, inv_std,
    gru (w_ih (3H, in), w_hh (3H, H), b_ih, b_hh; gates r, z, n as torch's) or None, layers
    [(W (out, in), b, activation)]."""

    def __init__(self, path):
        with open(path, "rb") as f:
            r = _Reader(f.read(), path)
        if r.take(8) != POLICY_MAGIC:
            raise PolicyFileError(f"'{path}': not a policy file")
        version = r.u32()
        if version not in (1, 2, 3):
            raise PolicyFileError(f"'{path}': unsupported policy file version {version} "
                                  "(this reader reads 1 to 3)")
        n = r.u32()
        if n > 64:
            raise PolicyFileError(f"'{path}': corrupt policy file (task name)")
        try:
            self.task = r.take(n).decode()
        except UnicodeDecodeError:
            raise PolicyFileError(f"'{path}': corrupt policy file (task name)") from None
        self.head = HEADS.get(r.u32())
        if self.head is None:
            raise PolicyFileError(f"'{path}': corrupt policy file (head)")
        self.view = VIEWS.get(r.u32()) if version >= 2 else "student"
        if self.view is None:
            raise PolicyFileError(f"'{path}': corrupt policy file (view)")
        self.memory = MEMORIES.get(r.u32()) if version >= 3 else "flags"
        if self.memory is None:
            raise PolicyFileError(f"'{path}': corrupt policy file (memory)")
        self.num_options, dim = r.i32(), r.i32()
        if not 0 < dim <= 100000:
            raise PolicyFileError(f"'{path}': corrupt policy file (shapes)")
        self.mean, self.inv_std = r.f32(dim), r.f32(dim)
        self.gru = None
        net_in = dim
        if self.memory == "gru":
            if r.take(8) != GRU_MAGIC or r.u32() != 1:
                raise PolicyFileError(f"'{path}': not a critiq GRU after the normaliser")
            n_in, hidden = r.u32(), r.u32()
            if n_in != dim or not 0 < hidden <= 1 << 16:
                raise PolicyFileError(f"'{path}': corrupt GRU header (sizes {n_in}, {hidden})")
            if r.u64() != 3 * hidden * (n_in + hidden + 2):
                raise PolicyFileError(f"'{path}': corrupt GRU header")
            w_ih = r.f32(3 * hidden * n_in).reshape(n_in, 3 * hidden).T  # column-major (3H, in)
            w_hh = r.f32(3 * hidden * hidden).reshape(hidden, 3 * hidden).T
            self.gru = (w_ih, w_hh, r.f32(3 * hidden), r.f32(3 * hidden))
            net_in = hidden
        if r.take(8) != MLP_MAGIC or r.u32() != 1:
            raise PolicyFileError(f"'{path}': not a critiq MLP after the header")
        layers = r.u32()
        if not 2 <= layers <= 64:
            raise PolicyFileError(f"'{path}': corrupt MLP header ({layers} layer sizes)")
        sizes = [r.u32() for _ in range(layers)]
        if not all(0 < k <= 1 << 20 for k in sizes):
            raise PolicyFileError(f"'{path}': corrupt MLP header (layer sizes {sizes})")
        codes = r.u32(), r.u32()
        if not all(0 <= c < len(ACTIVATIONS) for c in codes):
            raise PolicyFileError(f"'{path}': corrupt MLP header (activation {max(codes)})")
        hidden, output = ACTIVATIONS[codes[0]], ACTIVATIONS[codes[1]]
        params = r.u64()
        if params != sum(sizes[i] * sizes[i + 1] + sizes[i + 1] for i in range(len(sizes) - 1)):
            raise PolicyFileError(f"'{path}': corrupt MLP header")
        if sizes[0] != net_in:
            raise PolicyFileError(f"'{path}': the network reads {sizes[0]} inputs, "
                                  f"{'the GRU state has' if self.gru is not None else 'the normaliser has'} {net_in}")
        self.layers = []
        for i in range(len(sizes) - 1):
            fan_in, fan_out = sizes[i], sizes[i + 1]
            w = r.f32(fan_in * fan_out).reshape(fan_in, fan_out).T  # stored column-major (out, in)
            b = r.f32(fan_out)
            self.layers.append((w, b, output if i == len(sizes) - 2 else hidden))
        if r.pos != len(r.data):
            raise PolicyFileError(f"'{path}': {len(r.data) - r.pos} bytes after the network")
        self.sizes = sizes

    @property
    def action_dim(self):
        return self.sizes[-1] // 2 if self.head == "tanh_gaussian" else self.sizes[-1]

    def act(self, obs, episode=None):
        """Deterministic actions for observations of its view (batch, dim) or (dim,), as the C++
        NetAction computes them (in float64 here). A GRU student reads (steps, dim) in step order
        with `episode` (steps,) each step's episode number: its state is zeroed where it changes."""
        x = (np.asarray(obs, dtype=np.float64) - self.mean) * self.inv_std
        if self.gru is not None:
            x = self._gru_states(np.atleast_2d(x), episode)
        return self._head(x)

    def _gru_states(self, x, episode):
        w_ih, w_hh, b_ih, b_hh = (a.astype(np.float64) for a in self.gru)
        hidden = w_hh.shape[1]
        episode = np.zeros(len(x), dtype=np.int64) if episode is None else np.asarray(episode)
        gi = x @ w_ih.T + b_ih
        out = np.empty((len(x), hidden))
        h = np.zeros(hidden)
        for t in range(len(x)):
            if t == 0 or episode[t] != episode[t - 1]:
                h = np.zeros(hidden)
            gh = w_hh @ h + b_hh
            r = 1.0 / (1.0 + np.exp(-(gi[t, :hidden] + gh[:hidden])))
            z = 1.0 / (1.0 + np.exp(-(gi[t, hidden:2 * hidden] + gh[hidden:2 * hidden])))
            n = np.tanh(gi[t, 2 * hidden:] + r * gh[2 * hidden:])
            h = (1.0 - z) * n + z * h
            out[t] = h
        return out

    def _head(self, x):
        for w, b, act in self.layers:
            x = x @ w.T.astype(np.float64) + b
            if act == "relu":
                x = np.maximum(x, 0.0)
            elif act == "tanh":
                x = np.tanh(x)
        if self.head == "tanh_gaussian":
            return np.tanh(x[..., :self.action_dim])
        return x

    def __repr__(self):
        acts = "/".join(a for _, _, a in self.layers)
        gru = f", gru {self.gru[1].shape[1]}" if self.gru is not None else ""
        return (f"Policy({self.task}, {self.num_options} options, {self.head}, {self.view} view, memory {self.memory}"
                f"{gru}, sizes {self.sizes}, {acts})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    ap.add_argument("policy", help="a policy.bin")
    ap.add_argument("trace", nargs="?", help="a folder written by evaluate --policy POLICY --trace DIR: "
                                             "compare the actions")
    args = ap.parse_args(argv)
    try:
        p = Policy(args.policy)
    except (OSError, PolicyFileError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    print(p)
    if args.trace is not None:
        obs = np.load(f"{args.trace}/{p.view}_obs.npy", mmap_mode="r")
        act = np.load(f"{args.trace}/action.npy", mmap_mode="r")
        episode = np.load(f"{args.trace}/episode.npy") if p.gru is not None else None
        diff = np.abs(p.act(obs, episode) - act).max()
        print(f"{len(obs)} steps, largest |numpy - C++| action difference {diff:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
