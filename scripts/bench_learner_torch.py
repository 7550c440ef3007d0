#!/usr/bin/env python3
"""PyTorch twin of `cargo bench -p agent --bench learner`.

Times one DQN update (batch 64, obs 4 -> 256 -> 256 -> 2, Adam, Huber with
IS weights, soft target update, TD errors back to the host) and batch-1 greedy
action latency on the CPU, printing p50 / mean microseconds in the same format.

    python scripts/bench_learner_torch.py [--threads 1] [--iters 2000] [--fused]

Use the same thread count as the Rust bench (RAYON_NUM_THREADS there).
"""

import numpy as np
import torch
import torch.nn.functional as F
import torch_bench  # scripts/torch_bench.py

OBS, ACTIONS, BATCH = 4, 2, 64


def mlp():
    return torch.nn.Sequential(
        torch.nn.Linear(OBS, 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, ACTIONS),
    )


def make_batch(rng):
    return dict(
        obs=rng.uniform(-1, 1, (BATCH, OBS)).astype(np.float32),
        next_obs=rng.uniform(-1, 1, (BATCH, OBS)).astype(np.float32),
        actions=rng.integers(0, ACTIONS, BATCH).astype(np.int64),
        rewards=np.ones(BATCH, np.float32),
        terminated=(rng.uniform(size=BATCH) < 0.05).astype(np.float32),
        weights=rng.uniform(0.5, 1.0, BATCH).astype(np.float32),
    )


def report(name, wall):
    p50, mean, p90 = torch_bench.summary([s * 1e6 for s in wall])
    print(f"{name:<24} p50 {p50:>8.1f} us  mean {mean:>8.1f} us  p90 {p90:>8.1f} us  (n = {len(wall)})")


def main():
    ap = torch_bench.parser(iters=2000)
    ap.add_argument("--fused", action="store_true", help="torch.optim.Adam(fused=True)")
    args = torch_bench.start(ap)
    fused = " (fused)" if args.fused else ""
    torch_bench.header("learner", f"batch {BATCH}, {OBS}-256-256-{ACTIONS}, Adam{fused}")

    online, target = mlp(), mlp()
    target.load_state_dict(online.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    opt = torch.optim.Adam(online.parameters(), lr=1e-4, fused=args.fused or None)
    on_params, tg_params = list(online.parameters()), list(target.parameters())
    gamma, eta = 0.99, 0.005
    rng = np.random.default_rng(1)
    batches = [make_batch(rng) for _ in range(16)]

    def update(b):
        obs = torch.from_numpy(b["obs"])
        next_obs = torch.from_numpy(b["next_obs"])
        a = torch.from_numpy(b["actions"])
        r = torch.from_numpy(b["rewards"])
        term = torch.from_numpy(b["terminated"])
        w = torch.from_numpy(b["weights"])
        with torch.no_grad():
            y = r + gamma * (1.0 - term) * target(next_obs).max(1).values
        q_sa = online(obs).gather(1, a.unsqueeze(1)).squeeze(1)
        loss = (w * F.smooth_l1_loss(q_sa, y, reduction="none")).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(tg_params, on_params, eta)
            td = (y - q_sa).tolist()
        return loss.item(), q_sa.mean().item(), td

    def greedy(o):
        return online(torch.from_numpy(o)).argmax(1).tolist()

    warmup = args.iters // 10 + 10
    wall, _ = torch_bench.time_calls(update, batches, warmup, args.iters)
    report("update (batch 64)", wall)

    obs = [rng.uniform(0, 1, (1, OBS)).astype(np.float32) for _ in range(64)]
    with torch.inference_mode():
        wall, _ = torch_bench.time_calls(greedy, obs, warmup, args.iters)
    report("greedy (batch 1)", wall)


if __name__ == "__main__":
    main()
