"""PyTorch's nn.GRU on the work of `bench_mlp --gru IN,HIDDEN`: a training step (SEQ_LEN steps of
BATCH sequences forward, MSE on every step's output, backward through the steps, Adam) and one
step of one sample without gradients, one thread. Prints one line of JSON (as bench_mlp's
gru_results entries). Runs under any Python with torch:

    python python/analysis/peers/torch_gru.py --gru 32,64 --seq-len 16 --gru-batch 32 [--seconds 2]
"""
import argparse
import json
import statistics
import time


def median_rate(seconds, step, rounds=5):
    """Calls per second of step(): the median of `rounds` rounds of about `seconds` each (as
    bench_rate.h's MedianRate)."""
    step()  # warm-up
    rates = []
    for _ in range(rounds):
        n, start = 0, time.perf_counter()
        while True:
            step()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
        rates.append(n / elapsed)
    return statistics.median(rates)


def bench(inp, hidden, seq_len, batch, seconds, seed):
    import torch
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    gru = torch.nn.GRU(inp, hidden)  # (seq, batch, feature), as our time-major columns
    opt = torch.optim.Adam(gru.parameters(), lr=1e-4)
    x = torch.rand(seq_len, batch, inp) * 2 - 1
    target = torch.rand(seq_len, batch, hidden) * 2 - 1
    h0 = torch.zeros(1, batch, hidden)
    loss_fn = torch.nn.MSELoss()

    def train():
        opt.zero_grad(set_to_none=False)
        out, _ = gru(x, h0)
        loss_fn(out, target).backward()
        opt.step()

    one = torch.rand(1, 1, inp)
    state = [torch.zeros(1, 1, hidden)]

    def infer():
        with torch.no_grad():
            _, state[0] = gru(one, state[0])

    params = sum(p.numel() for p in gru.parameters())
    return {"net": f"torch gru {inp}-{hidden}", "params": params, "train_steps_per_s": median_rate(seconds, train),
            "infer_calls_per_s": median_rate(seconds, infer), "torch": torch.__version__}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--gru", default="32,64", help="input and hidden size, e.g. 32,64")
    p.add_argument("--seq-len", type=int, default=16)
    p.add_argument("--gru-batch", type=int, default=32)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    inp, hidden = (int(v) for v in args.gru.split(","))
    print(json.dumps(bench(inp, hidden, args.seq_len, args.gru_batch, args.seconds, args.seed)))


if __name__ == "__main__":
    main()
