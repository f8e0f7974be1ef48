"""A numpy reader of policy.bin (student.h: magic CRQPOL, version 2, task, head, view, options,
the observation normaliser, then the MLP file format of mlp.h) and its forward pass, so that Python
gets the C++ student's actions without the binaries.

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
    num_options, mean, inv_std, layers [(W (out, in), b, activation)]."""

    def __init__(self, path):
        with open(path, "rb") as f:
            r = _Reader(f.read(), path)
        if r.take(8) != POLICY_MAGIC:
            raise PolicyFileError(f"'{path}': not a policy file")
        version = r.u32()
        if version not in (1, 2):
            raise PolicyFileError(f"'{path}': unsupported policy file version {version} "
                                  "(this reader reads 1 and 2)")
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
        self.num_options, dim = r.i32(), r.i32()
        if not 0 < dim <= 100000:
            raise PolicyFileError(f"'{path}': corrupt policy file (shapes)")
        self.mean, self.inv_std = r.f32(dim), r.f32(dim)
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
        if sizes[0] != dim:
            raise PolicyFileError(f"'{path}': the network reads {sizes[0]} inputs, the normaliser has {dim}")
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

    def act(self, obs):
        """Deterministic actions for observations of its view (batch, dim) or (dim,), as the C++
        NetAction computes them (in float64 here)."""
        x = (np.asarray(obs, dtype=np.float64) - self.mean) * self.inv_std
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
        return f"Policy({self.task}, {self.num_options} options, {self.head}, {self.view} view, sizes {self.sizes}, {acts})"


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
        diff = np.abs(p.act(obs) - act).max()
        print(f"{len(obs)} steps, largest |numpy - C++| action difference {diff:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
