#!/usr/bin/env python3
"""Our DQN's update against Stable-Baselines3's, step by step: the same batches
from the same initial weights, through SB3's own `DQN.train()` and target sync
(`DQN._on_step`) on one side and our `Dqn::update` (agent/examples/dqn_trace.rs)
on the other, with rl-baselines3-zoo's CartPole-v1 hyperparameters
(scripts/sb3/run.py's ZOO).

    cargo build --release -p agent --example dqn_trace
    .venv-sb3/bin/python scripts/sb3/compare_update.py [--seed 0] [--rounds 4] [--max-grad-norm 10] [--out FILE]

The batches are uniform draws (with replacement, as SB3's ReplayBuffer samples)
from transitions of a uniform random policy on CartPole-v1; truncated steps are
stored as not terminated (both bootstrap them). Each round is `gradient_steps`
updates on a fixed target, then the target is synced, as a training round of
either loop. Per update it compares the loss, every row's TD target and TD error
(measured before the step) and, after the updates ours saved, every weight; it
also reports SB3's gradient norm before clipping, to say whether `max_grad_norm`
acted. Prints a JSON summary (and writes it to --out).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch as th
from safetensors.numpy import load_file, save_file
from stable_baselines3 import DQN
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.dqn import dqn as sb3_dqn

sys.path.insert(0, str(Path(__file__).parent))
from run import ZOO  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV = "CartPole-v1"
HP = ZOO[("dqn", ENV)]


def transitions(n: int, seed: int) -> dict[str, np.ndarray]:
    """`n` steps of uniform random actions, autoreset between episodes."""
    env = gym.make(ENV)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    cols: dict[str, list] = {k: [] for k in ("obs", "actions", "rewards", "next_obs", "terminated")}
    for _ in range(n):
        a = int(env.action_space.sample())
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(cols, (obs, a, r, nxt, term)):
            cols[k].append(v)
        obs = env.reset()[0] if term or trunc else nxt
    return {
        "obs": np.asarray(cols["obs"], np.float32),
        "actions": np.asarray(cols["actions"], np.uint32),
        "rewards": np.asarray(cols["rewards"], np.float32),
        "next_obs": np.asarray(cols["next_obs"], np.float32),
        "terminated": np.asarray(cols["terminated"], np.uint8),
    }


def batches(data: dict[str, np.ndarray], k: int, m: int, seed: int) -> dict[str, np.ndarray]:
    idx = np.random.default_rng(seed).integers(0, len(data["obs"]), size=(k, m))
    return {name: np.ascontiguousarray(col[idx]) for name, col in data.items()}


def sb3_model(init: dict[str, np.ndarray], seed: int) -> DQN:
    """SB3's DQN with the zoo's hyperparameters, both nets set to our initial online net."""
    model = DQN("MlpPolicy", ENV, seed=seed, device="cpu", **HP)
    model.set_logger(Logger(folder=None, output_formats=[]))
    linears = [m for m in model.q_net.q_net if isinstance(m, th.nn.Linear)]
    with th.no_grad():
        for i, lin in enumerate(linears):
            lin.weight.copy_(th.from_numpy(init[f"online.layers.{i}.weight"]))
            lin.bias.copy_(th.from_numpy(init[f"online.layers.{i}.bias"]))
    model.q_net_target.load_state_dict(model.q_net.state_dict())
    return model


def run_sb3(model: DQN, b: dict[str, np.ndarray], rounds: int, steps: int, saves: list[int]) -> dict:
    """SB3's train() per round on our batches, then its own target sync; the
    online weights are kept after the updates named in `saves`."""
    k = 0

    def sample(batch_size, env=None):
        nonlocal k
        t = {n: th.from_numpy(v[k]) for n, v in b.items()}
        k += 1
        return ReplayBufferSamples(
            observations=t["obs"],
            actions=t["actions"].long().reshape(-1, 1),
            next_observations=t["next_obs"],
            dones=t["terminated"].float().reshape(-1, 1),
            rewards=t["rewards"].reshape(-1, 1),
        )

    seen: dict[str, list] = {"loss": [], "y": [], "q": [], "grad_norm": [], "weights": {}}
    huber, clip = sb3_dqn.F.smooth_l1_loss, th.nn.utils.clip_grad_norm_

    def loss_hook(current, target):
        seen["q"].append(current.detach().numpy().ravel().copy())
        seen["y"].append(target.detach().numpy().ravel().copy())
        loss = huber(current, target)
        seen["loss"].append(float(loss.detach()))
        return loss

    def clip_hook(params, max_norm, *a, **kw):
        norm = clip(params, max_norm, *a, **kw)
        seen["grad_norm"].append(float(norm))
        return norm

    opt_step = model.policy.optimizer.step

    def step_hook(*a, **kw):
        out = opt_step(*a, **kw)
        if k in saves:
            seen["weights"][k] = {n: p.detach().numpy().copy() for n, p in model.q_net.state_dict().items()}
        return out

    model.policy.optimizer.step = step_hook
    model.replay_buffer.sample = sample
    sb3_dqn.F.smooth_l1_loss = loss_hook
    th.nn.utils.clip_grad_norm_ = clip_hook
    try:
        for _ in range(rounds):
            model.train(gradient_steps=steps, batch_size=HP["batch_size"])
            # SB3's target sync: `_on_step` copies every target_update_interval env steps.
            model._n_calls = HP["target_update_interval"] - 1
            model._on_step()
    finally:
        sb3_dqn.F.smooth_l1_loss, th.nn.utils.clip_grad_norm_ = huber, clip
    return seen


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / ||b||, over all the values."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-30))


def flat(weights: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    return np.concatenate([weights[n].ravel() for n in names])


def nudged(init: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every initial weight moved by one float32 ulp: the control's start."""
    return {n: np.nextafter(v, np.float32(np.inf)) if "layers" in n else v for n, v in init.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--transitions", type=int, default=20_000)
    ap.add_argument("--max-grad-norm", type=float, default=10.0, help="SB3's default, as the zoo leaves it")
    ap.add_argument("--trace-bin", type=Path, default=ROOT / "target/release/examples/dqn_trace")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if not args.trace_bin.exists():
        sys.exit(f"{args.trace_bin} not found: cargo build --release -p agent --example dqn_trace")
    th.set_num_threads(1)
    steps = HP["gradient_steps"]
    k, m = args.rounds * steps, HP["batch_size"]
    b = batches(transitions(args.transitions, args.seed), k, m, args.seed)
    saves = sorted({1, 2, 10} | {steps * r for r in range(1, args.rounds + 1)})

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        save_file(b, str(tmp / "batches.safetensors"))
        cmd = [str(args.trace_bin), str(tmp / "batches.safetensors"), str(tmp / "ours")]
        cmd += ["--lr", str(HP["learning_rate"]), "--gamma", str(HP["gamma"])]
        cmd += ["--target-every", str(steps), "--max-grad-norm", str(args.max_grad_norm), "--seed", str(args.seed)]
        cmd += ["--save", ",".join(map(str, saves))]
        subprocess.run(cmd, check=True)
        init = load_file(str(tmp / "ours" / "init.safetensors"))
        trace = load_file(str(tmp / "ours" / "trace.safetensors"))
        ours = {s: load_file(str(tmp / "ours" / f"step{s}.safetensors")) for s in saves}

    def sb3(start: dict[str, np.ndarray]) -> dict:
        model = sb3_model(start, args.seed)
        model.max_grad_norm = args.max_grad_norm
        return run_sb3(model, b, args.rounds, steps, saves)

    ref, control = sb3(init), sb3(nudged(init))
    sb3_names = list(ref["weights"][steps])
    # SB3's `q_net.{2i}.weight` is our `online.layers.{i}.weight`.
    our_names = [f"online.layers.{int(n.split('.')[1]) // 2}.{n.split('.')[2]}" for n in sb3_names]
    loss_ref, td_ref = np.asarray(ref["loss"]), np.stack(ref["y"]) - np.stack(ref["q"])

    def against_ref(loss: np.ndarray, td: np.ndarray, weights_at) -> dict:
        """How far a run is from SB3's, per round and after the saved updates."""
        rounds = [slice(r * steps, (r + 1) * steps) for r in range(args.rounds)]
        return {
            "loss_rel_diff_max_per_round": [float(np.max(np.abs(loss[r] - loss_ref[r]) / loss_ref[r])) for r in rounds],
            "td_error_abs_diff_max_per_round": [float(np.abs(td[r] - td_ref[r]).max()) for r in rounds],
            "weights_rel_l2_diff": {str(s): rel_l2(weights_at(s), flat(ref["weights"][s], sb3_names)) for s in saves},
        }

    summary = {
        "about": "our Dqn::update against SB3's DQN.train() on the same batches from the same weights; "
        "control: SB3 against itself from weights one float32 ulp apart",
        "env": ENV,
        "seed": args.seed,
        "updates": k,
        "rounds": args.rounds,
        "batch_size": m,
        "hyperparameters": {kk: HP[kk] for kk in ("learning_rate", "gamma", "gradient_steps", "batch_size")},
        "max_grad_norm": args.max_grad_norm,
        "sb3_grad_norm": {
            "median": float(np.median(ref["grad_norm"])),
            "max": float(np.max(ref["grad_norm"])),
            "clipped_updates": int(np.sum(np.asarray(ref["grad_norm"]) > args.max_grad_norm)),
        },
        "td_target_abs_max": float(np.abs(np.stack(ref["y"])).max()),
        "loss_sb3_first_last": [float(loss_ref[0]), float(loss_ref[-1])],
        "ours_vs_sb3": against_ref(trace["loss"], trace["td_errors"], lambda s: flat(ours[s], our_names)),
        "sb3_nudged_vs_sb3": against_ref(
            np.asarray(control["loss"]),
            np.stack(control["y"]) - np.stack(control["q"]),
            lambda s: flat(control["weights"][s], sb3_names),
        ),
        "versions": {"sb3": stable_baselines3.__version__, "torch": th.__version__},
    }
    text = json.dumps(summary, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
