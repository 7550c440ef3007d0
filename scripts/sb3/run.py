#!/usr/bin/env python3
"""One Stable-Baselines3 run (DQN, TD3 or SAC) with rl-baselines3-zoo's tuned
hyperparameters for its env, the counterpart of one `agent train` run; prints one
JSON line on stdout (nothing else goes there).

    .venv-sb3/bin/python scripts/sb3/run.py --algo dqn --env CartPole-v1 --seed 0 \\
        [--steps 50000] [--eval-interval 2500] [--eval-episodes 20] [--threads 0]

Evaluation follows the agent's protocol: every --eval-interval env steps, and once
more at the end if the last step is not a multiple of it, --eval-episodes greedy
(deterministic) episodes on an env of its own, every episode's return kept.
Training stops at exactly --steps env steps (SB3 would otherwise finish its last
rollout of train_freq steps), so the evaluation steps are the agent's. Torch keeps
its default thread count unless --threads is given (the JSON says which). Runs in
the optional environment of scripts/sb3/requirements.txt; scripts/bench_sb3.py and
scripts/experiments/harness.py launch it.
"""

from __future__ import annotations

import argparse
import inspect
import json
import resource
import sys
import time

T0 = time.perf_counter()

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import stable_baselines3  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import DQN, SAC, TD3  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

ALGOS = {"dqn": DQN, "td3": TD3, "sac": SAC}

#: rl-baselines3-zoo's hyperparams/{algo}.yml (commit 22e3ff2, April 2026), per
#: (algo, env), less n_timesteps (that is --steps) and policy (MlpPolicy). The
#: zoo's `noise_type: normal` / `noise_std` become NormalActionNoise below.
ZOO = {
    # dqn.yml, CartPole-v1 ("Almost Tuned")
    ("dqn", "CartPole-v1"): dict(
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=100_000,
        learning_starts=1000,
        gamma=0.99,
        target_update_interval=10,
        train_freq=256,
        gradient_steps=128,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[256, 256]),
    ),
    # dqn.yml, LunarLander-v3 ("Tuned")
    ("dqn", "LunarLander-v3"): dict(
        learning_rate=6.3e-4,
        batch_size=128,
        buffer_size=50_000,
        learning_starts=0,
        gamma=0.99,
        target_update_interval=250,
        train_freq=4,
        gradient_steps=-1,
        exploration_fraction=0.12,
        exploration_final_eps=0.1,
        policy_kwargs=dict(net_arch=[256, 256]),
    ),
    # td3.yml, Pendulum-v1
    ("td3", "Pendulum-v1"): dict(
        gamma=0.98,
        buffer_size=200_000,
        learning_starts=10_000,
        noise_type="normal",
        noise_std=0.1,
        gradient_steps=1,
        train_freq=1,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[400, 300]),
    ),
    # td3.yml, BipedalWalker-v3
    ("td3", "BipedalWalker-v3"): dict(
        gamma=0.98,
        buffer_size=200_000,
        learning_starts=10_000,
        noise_type="normal",
        noise_std=0.1,
        gradient_steps=1,
        train_freq=1,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[400, 300]),
    ),
    # sac.yml, Pendulum-v1 (only the learning rate; the rest are SAC's defaults)
    ("sac", "Pendulum-v1"): dict(learning_rate=1e-3),
}
#: Constructor arguments that are not hyperparameters (or are replaced by ZOO's noise).
NOT_HYPER = {
    "self",
    "policy",
    "env",
    "verbose",
    "seed",
    "device",
    "tensorboard_log",
    "_init_setup_model",
    "stats_window_size",
    "action_noise",
}


class Eval(BaseCallback):
    """Greedy evaluation every `interval` env steps and at the end; stops at `steps`."""

    def __init__(self, env, interval: int, episodes: int, steps: int):
        super().__init__()
        self.env, self.interval, self.episodes, self.steps = env, interval, episodes, steps
        self.evals: list[dict] = []
        self.seconds = 0.0

    def evaluate(self) -> None:
        t = time.perf_counter()
        returns, _ = evaluate_policy(
            self.model, self.env, n_eval_episodes=self.episodes, deterministic=True, return_episode_rewards=True
        )
        self.seconds += time.perf_counter() - t
        self.evals.append(
            {"step": self.num_timesteps, "mean": float(np.mean(returns)), "returns": [float(r) for r in returns]}
        )

    def _on_step(self) -> bool:
        if self.interval > 0 and self.num_timesteps % self.interval == 0:
            self.evaluate()
        return self.num_timesteps < self.steps

    def _on_training_end(self) -> None:
        if not self.evals or self.evals[-1]["step"] != self.num_timesteps:
            self.evaluate()


def hyperparameters(algo: str, env: str) -> dict:
    """The constructor's defaults with the zoo's values laid over them: everything the run used."""
    if (algo, env) not in ZOO:
        raise SystemExit(f"no rl-baselines3-zoo hyperparameters here for {algo} on {env}: {sorted(ZOO)}")
    defaults = {
        k: p.default
        for k, p in inspect.signature(ALGOS[algo].__init__).parameters.items()
        if k not in NOT_HYPER and p.default is not inspect.Parameter.empty
    }
    return {**defaults, **ZOO[algo, env]}


def make_model(algo: str, env: str, seed: int, device: str, hyper: dict):
    kwargs = {k: v for k, v in hyper.items() if k not in ("noise_type", "noise_std")}
    if hyper.get("noise_type") == "normal":
        n = gym.make(env).action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), hyper["noise_std"] * np.ones(n))
    return ALGOS[algo]("MlpPolicy", env, seed=seed, device=device, verbose=0, **kwargs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--algo", choices=sorted(ALGOS), default="dqn")
    ap.add_argument("--env", default="CartPole-v1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-interval", type=int, default=2500)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--device", default="cpu", help="torch device of the model (default: cpu, as the agent)")
    ap.add_argument(
        "--threads", type=int, default=0, help="torch.set_num_threads(N) first; 0 (default): torch's own default"
    )
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    hyper = hyperparameters(args.algo, args.env)
    t_setup = time.perf_counter()
    eval_env = DummyVecEnv([lambda: Monitor(gym.make(args.env))])
    eval_env.seed(args.seed + 10_000)
    model = make_model(args.algo, args.env, args.seed, args.device, hyper)
    callback = Eval(eval_env, args.eval_interval, args.eval_episodes, args.steps)
    t_learn = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=callback)
    t_end = time.perf_counter()

    out = {
        "system": f"sb3-{args.algo}",
        "algo": args.algo,
        "env": args.env,
        "seed": args.seed,
        "steps": model.num_timesteps,
        "episodes": int(model._episode_num),
        "updates": int(model._n_updates),
        "final_return": callback.evals[-1]["mean"],
        "evals": callback.evals,
        # From the first line of this module: imports, setup and training.
        "inner_wall_s": t_end - T0,
        "import_s": t_setup - T0,
        "setup_s": t_learn - t_setup,
        "learn_s": t_end - t_learn,
        "eval_s": callback.seconds,
        # This process alone (DummyVecEnv steps the envs in it); Linux reports KiB.
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "torch_num_threads": torch.get_num_threads(),
        "device": str(model.device),
        "versions": {
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gym.__version__,
        },
        "hyperparameters": hyper,
    }
    print(json.dumps(out, default=str), flush=True)


if __name__ == "__main__":
    main()
