#!/usr/bin/env python3
"""One Stable-Baselines3 DQN run on CartPole-v1 with rl-baselines3-zoo's tuned
hyperparameters (hyperparams/dqn.yml), the counterpart of `agent train --algo dqn
--env CartPole-v1`; prints one JSON line on stdout (nothing else goes there).

    .venv-sb3/bin/python scripts/sb3/run_dqn.py --seed 0 [--steps 50000]

Evaluation follows the agent's protocol (EvalCallback's, with n_eval_episodes=20):
every --eval-interval env steps, and once more at the end if the last step is not
a multiple of it, --eval-episodes deterministic episodes on an env of its own.
Torch keeps its default thread count unless --threads is given (the JSON says
which). Runs in the optional
environment of scripts/sb3/requirements.txt; scripts/bench_sb3.py launches it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

T0 = time.perf_counter()

import gymnasium as gym  # noqa: E402
import stable_baselines3  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import DQN  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

ENV = "CartPole-v1"
#: rl-baselines3-zoo, hyperparams/dqn.yml, CartPole-v1 (n_timesteps 5e4 is --steps).
ZOO = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000,
           gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
           exploration_fraction=0.16, exploration_final_eps=0.04,
           policy_kwargs=dict(net_arch=[256, 256]))


class Eval(BaseCallback):
    """Greedy evaluation every `interval` env steps and at the end of training."""

    def __init__(self, env, interval: int, episodes: int):
        super().__init__()
        self.env, self.interval, self.episodes = env, interval, episodes
        self.curve: list[dict] = []
        self.seconds = 0.0

    def evaluate(self) -> None:
        t = time.perf_counter()
        mean, std = evaluate_policy(self.model, self.env, n_eval_episodes=self.episodes, deterministic=True)
        self.seconds += time.perf_counter() - t
        self.curve.append({"step": self.num_timesteps, "mean_return": float(mean), "std_return": float(std)})

    def _on_step(self) -> bool:
        if self.interval > 0 and self.num_timesteps % self.interval == 0:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.curve or self.curve[-1]["step"] != self.num_timesteps:
            self.evaluate()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-interval", type=int, default=2500)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--device", default="cpu", help="torch device of the model (default: cpu, as the agent)")
    ap.add_argument("--threads", type=int, default=0,
                    help="torch.set_num_threads(N) first; 0 (default): torch's own default")
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    t_setup = time.perf_counter()
    eval_env = DummyVecEnv([lambda: Monitor(gym.make(ENV))])
    eval_env.seed(args.seed + 10_000)
    model = DQN("MlpPolicy", ENV, seed=args.seed, device=args.device, verbose=0, **ZOO)
    callback = Eval(eval_env, args.eval_interval, args.eval_episodes)
    t_learn = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=callback)
    t_end = time.perf_counter()

    out = {
        "system": "sb3-dqn", "seed": args.seed, "steps": model.num_timesteps,
        "episodes": int(model._episode_num),
        "updates": int(model._n_updates),
        "final_return": callback.curve[-1]["mean_return"],
        "eval_curve": callback.curve,
        # From the first line of this module: imports, setup and training.
        "inner_wall_s": t_end - T0,
        "import_s": t_setup - T0, "setup_s": t_learn - t_setup, "learn_s": t_end - t_learn,
        "eval_s": callback.seconds,
        "torch_num_threads": torch.get_num_threads(), "device": str(model.device),
        "versions": {"python": sys.version.split()[0], "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__, "gymnasium": gym.__version__},
        "hyperparameters": {**ZOO, "max_grad_norm": model.max_grad_norm, "tau": model.tau,
                            "exploration_initial_eps": model.exploration_initial_eps},
    }
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
