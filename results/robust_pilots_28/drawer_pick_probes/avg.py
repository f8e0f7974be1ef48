"""Average the float regions (normaliser and MLP weights) of policy files of one run."""
import struct, sys, numpy as np
from critiq_retry import policy

def regions(data):
    r = policy._Reader(data, "x"); r.take(8); r.u32(); n = r.u32(); r.take(n); r.u32(); r.i32(); dim = r.i32()
    out = [(r.pos, dim * 2)]; r.f32(dim); r.f32(dim)
    r.take(8); r.u32(); sizes = [r.u32() for _ in range(r.u32())]; r.u32(); r.u32(); r.u64()
    p0 = r.pos; total = sum(sizes[i] * sizes[i + 1] + sizes[i + 1] for i in range(len(sizes) - 1))
    out.append((p0, total)); assert p0 + 4 * total == len(data)
    return out

def average(paths, out):
    datas = [open(p, "rb").read() for p in paths]
    base = bytearray(datas[0])
    for pos, n in regions(datas[0]):
        arr = np.mean([np.frombuffer(d, dtype="<f4", count=n, offset=pos).astype(np.float64) for d in datas], axis=0)
        base[pos:pos + 4 * n] = arr.astype("<f4").tobytes()
    open(out, "wb").write(bytes(base))

if __name__ == "__main__":
    average(sys.argv[2:], sys.argv[1])
