"""Run by the client-only venv (test_client_alone.py): the cross-entropy method with a linear
policy on a server's CartPole-v1, one RemoteVectorEnv whose copies act with the candidates.

    python cem_cartpole.py URL   ->  one JSON line: what is importable, the returns reached
"""

from __future__ import annotations

import importlib.util
import json
import sys

import env_client
import numpy as np
from env_client import RemoteVectorEnv

CANDIDATES = 24
ELITE = 6
MEAN_COPIES = 8  # copies acting with the mean policy: its return, measured each iteration
ITERATIONS = 20
TARGET = 475.0  # the mean policy's mean return that ends the run


def episode_returns(envs: RemoteVectorEnv, weights: np.ndarray, seed: int) -> np.ndarray:
    """The first episode's return of each copy, copy i acting by the sign of weights[i] . obs."""
    obs, _ = envs.reset(seed=seed)
    returns = np.zeros(envs.num_envs)
    done = np.zeros(envs.num_envs, dtype=bool)
    while not done.all():
        actions = (np.einsum("nd,nd->n", obs, weights) > 0).astype(np.int64)
        obs, reward, terminated, truncated, _ = envs.step(actions)
        returns += np.where(done, 0.0, reward)  # a finished copy's later episodes do not count
        done |= terminated | truncated
    return returns


def main(url: str) -> None:
    rng = np.random.default_rng(0)
    envs = RemoteVectorEnv("CartPole-v1", num_envs=CANDIDATES + MEAN_COPIES, url=url, seed=0)
    mean, std = np.zeros(4), np.ones(4)
    history = []
    try:
        for iteration in range(ITERATIONS):
            candidates = mean + std * rng.standard_normal((CANDIDATES, 4))
            weights = np.vstack([candidates, np.tile(mean, (MEAN_COPIES, 1))])
            returns = episode_returns(envs, weights, seed=1000 * iteration)
            history.append(float(returns[CANDIDATES:].mean()))
            if history[-1] >= TARGET:
                break
            elite = candidates[np.argsort(returns[:CANDIDATES])[-ELITE:]]
            mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.05
    finally:
        envs.close()
    heavy = ["mujoco", "dm_control", "cv2", "Box2D", "env_server"]
    print(
        json.dumps(
            {
                "client_file": env_client.__file__,
                "importable": [name for name in heavy if importlib.util.find_spec(name) is not None],
                "history": history,
                "target": TARGET,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
