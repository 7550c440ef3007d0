"""What backtrack sampling does to a batch when every episode ends by the time
limit: the share of the batch from the last 10 steps of episodes, the
effective number of distinct transitions (1 / sum P(i)^2, as a fraction of
the buffer) and the mean importance weight of a sampled transition (the
factor the critic's step is scaled by, against uniform replay's 1), from the
definition in docs/BACKTRACK.md with its defaults (h0 2, kappa 0.5, rho 0.2,
beta0 0.4, h_max the episode length).

    .venv/bin/python scripts/experiments/bt_weights.py
"""

from __future__ import annotations

import numpy as np

#: name -> (episode length, learner steps of the run): the Robot 2D arm at
#: 50,000 env steps and dm_control reacher/easy at 100,000, learning from 1,000.
TASKS = {"Robot2DReach-v0": (100, 49_000), "dm_control/reacher/easy": (1_000, 99_000)}


def batch_stats(episodes: int, length: int, step: int, total: int, h0=2.0, kappa=0.5, rho=0.2, beta0=0.4):
    h = h0 + (length - h0) * min(1.0, step / (kappa * total))
    beta = beta0 + (1.0 - beta0) * step / total
    d = np.tile(np.arange(length, dtype=float), episodes)  # distance to the episode's end
    w = np.exp(-d / h)  # lambda_trunc scales every weight alike and cancels
    p = (1 - rho) * w / w.sum() + rho / d.size
    u = (d.size * p) ** -beta
    u /= u.max()
    return h, p[d < 10].sum(), 1.0 / (p**2).sum() / d.size, (p * u).sum()


def main() -> None:
    print(
        "| task | learner step | episodes in the buffer | h(l) | batch share from the last 10 steps "
        "| effective transitions / buffer | mean IS weight |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, (length, total) in TASKS.items():
        for step in (1_000, 2_000, 10_000, 25_000, total):
            episodes = (step + 1_000) // length  # one update per env step after 1,000 warm-up steps
            h, last10, ess, mean_u = batch_stats(episodes, length, step, total)
            print(f"| {name} | {step:,} | {episodes:,} | {h:.0f} | {last10:.2f} | {ess:.2f} | {mean_u:.2f} |")


if __name__ == "__main__":
    main()
