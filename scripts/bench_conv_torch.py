#!/usr/bin/env python3
"""PyTorch twin of `cargo bench -p agent --bench conv`.

Times one training step of the Table II Q-net (three Conv2d + BatchNorm2d +
ReLU, then 512, then the action values) at batch 32 on 84x84x3 uint8 frames:
scale to [0, 1], forward in training mode, Huber loss on Q(s, a) against a
fixed target, backward, Adam. Also the evaluation-mode forward of the same
batch (acting, target values). Prints p50 / mean milliseconds in the same
format as the Rust bench.

    /tmp/torch-venv/bin/python scripts/bench_conv_torch.py [--threads 1] [--iters 50]

Use the same thread count as the Rust bench (RAYON_NUM_THREADS there). Each
line gives wall-clock and on-CPU time per call (`time.process_time_ns()`, all
threads, as the Rust bench counts): on a shared machine the CPU time is the
steadier figure.
The convolutions have no bias, as in the Rust net: BatchNorm's beta absorbs it.
"""

import numpy as np
import torch
import torch.nn.functional as F
import torch_bench  # scripts/torch_bench.py

BATCH, SIZE, CHANNELS, ACTIONS = 32, 84, 3, 4


def q_net():
    def block(c_in, c_out, k, s):
        return [torch.nn.Conv2d(c_in, c_out, k, s, bias=False), torch.nn.BatchNorm2d(c_out), torch.nn.ReLU()]

    return torch.nn.Sequential(
        *block(CHANNELS, 32, 8, 4),
        *block(32, 64, 4, 2),
        *block(64, 64, 3, 1),
        torch.nn.Flatten(),
        torch.nn.Linear(64 * 7 * 7, 512),
        torch.nn.ReLU(),
        torch.nn.Linear(512, ACTIONS),
    )


def report(name, wall, cpu):
    (p50, mean, p90), (c50, cmean, _) = torch_bench.summary(wall), torch_bench.summary(cpu)
    print(
        f"{name:<36} p50 {p50:>8.2f} ms  mean {mean:>8.2f} ms  p90 {p90:>8.2f} ms  "
        f"cpu p50 {c50:>8.2f} ms  cpu mean {cmean:>8.2f} ms  (n = {len(wall)})"
    )


def main():
    args = torch_bench.start(torch_bench.parser(iters=50))
    torch_bench.header("conv", f"batch {BATCH}, {SIZE}x{SIZE}x{CHANNELS} uint8, Table II net, Adam")

    net = q_net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    rng = np.random.default_rng(1)
    # The server's layout: HWC uint8 frames.
    batches = [
        dict(
            obs=rng.integers(0, 256, (BATCH, SIZE, SIZE, CHANNELS), dtype=np.uint8),
            actions=rng.integers(0, ACTIONS, BATCH).astype(np.int64),
            y=rng.uniform(-1, 1, BATCH).astype(np.float32),
        )
        for _ in range(4)
    ]

    def images(b):
        return torch.from_numpy(b["obs"]).permute(0, 3, 1, 2).float().div_(255.0)

    def step(b):
        net.train()
        q = net(images(b))
        q_sa = q.gather(1, torch.from_numpy(b["actions"]).unsqueeze(1)).squeeze(1)
        loss = F.smooth_l1_loss(q_sa, torch.from_numpy(b["y"]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.item()

    def act(b):
        net.eval()
        with torch.inference_mode():
            return net(images(b)).argmax(1).tolist()

    warmup = args.iters // 10 + 3
    for name, fn in [("train step (batch 32), torch", step), ("eval forward (batch 32), torch", act)]:
        wall, cpu = torch_bench.time_calls(fn, batches, warmup, args.iters)
        report(name, [s * 1e3 for s in wall], [s * 1e3 for s in cpu])


if __name__ == "__main__":
    main()
