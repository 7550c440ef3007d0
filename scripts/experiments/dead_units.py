"""Are a pixel DDPG / TD3 run's heads alive? Loads the run's latest
checkpoint, renders 60 frames of its grasp task under uniform random
actions, runs the conv stack (BatchNorm in evaluation mode, as when acting)
and the heads of the online actor and critic 0 in numpy, and prints, per
head, how many first-layer units are positive on at least one frame, and
how many distinct actions the actor gives. A ReLU unit negative on every
frame gets no gradient again; an actor whose first layer is all dead gives
one action for every frame. It also prints the actor's pre-tanh outputs
`z` (mean |z|, max |z|: past about 3 the tanh has no slope left) and the
critic's slope in the action at the actor's actions, mean |dQ/da| (central
differences of 0.01), the pull that `action_l2` must balance.

    .venv/bin/python scripts/experiments/dead_units.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import tomllib

os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np  # noqa: E402
import sweep  # noqa: E402
from actor_saturation import latest_learner, layer_norm, load_safetensors, mlp  # noqa: E402

sys.path.insert(0, str(sweep.ROOT / "env-server"))
from env_server.tasks.grasp import RobotGraspEnv  # noqa: E402

STRIDES = (4, 2, 1)  # Table VII's stack: 8/4, 4/2, 3/1
FRAMES = 60


def conv(x: np.ndarray, w: np.ndarray, stride: int) -> np.ndarray:
    """Valid convolution of HWC `x` with `w [kh, kw, c_in, c_out]`."""
    kh, kw = w.shape[:2]
    rows, cols = (x.shape[0] - kh) // stride + 1, (x.shape[1] - kw) // stride + 1
    out = np.empty((rows, cols, w.shape[3]), np.float32)
    for i in range(rows):
        for j in range(cols):
            out[i, j] = np.tensordot(x[i * stride : i * stride + kh, j * stride : j * stride + kw], w, axes=3)
    return out


def features(t: dict, net: str, frame: np.ndarray) -> np.ndarray:
    x = frame.astype(np.float32) / 255.0
    for layer, stride in enumerate(STRIDES):
        p = f"{net}.conv.{layer}."
        x = conv(x, t[p + "weight"], stride)
        x = (x - t[p + "bn.running_mean"]) / np.sqrt(t[p + "bn.running_var"] + 1e-5)
        x = np.maximum(x * t[p + "bn.weight"] + t[p + "bn.bias"], 0.0)
    return x.reshape(-1)


def first_layer(t: dict, net: str, x: np.ndarray, norm: bool) -> np.ndarray:
    """The head's first hidden layer's values, before its ReLU (or after its LayerNorm)."""
    h = x @ t[f"{net}.head.layers.0.weight"].T + t[f"{net}.head.layers.0.bias"]
    return layer_norm(h) if norm else h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    args = ap.parse_args()
    for run in args.runs:
        cfg = tomllib.loads((run / "config.toml").read_text())
        t = load_safetensors(latest_learner(run))
        norm = cfg.get("head_norm", False)
        size = cfg["pixel_size"]
        env = RobotGraspEnv(**cfg["env_kwargs"], render_mode="rgb_array", width=size, height=size)
        rng = np.random.default_rng(0)
        frames, proprio = [], []
        obs, _ = env.reset(seed=0)
        for k in range(FRAMES):
            frames.append(env.render())
            proprio.append(obs)
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 4))
            if terminated or truncated or k % 20 == 19:
                obs, _ = env.reset(seed=k)
        env.close()
        own = "actor.online.conv.0.weight" in t
        f_actor = np.stack([features(t, "actor.online" if own else "critic0.online", f) for f in frames])
        f_critic = f_actor if not own else np.stack([features(t, "critic0.online", f) for f in frames])
        x_actor = np.concatenate([f_actor, np.stack(proprio)], 1)
        z = mlp(t, "actor.online.head", x_actor, norm)
        a = np.tanh(z)

        def critic_input(a: np.ndarray, f_critic=f_critic, proprio=proprio) -> np.ndarray:
            # features, the action, the proprioceptive vector
            return np.concatenate([f_critic, a, np.stack(proprio)], 1)

        x_critic = critic_input(a)
        slope = (
            np.stack(
                [
                    mlp(t, "critic0.online.head", critic_input(a + e), norm)
                    - mlp(t, "critic0.online.head", critic_input(a - e), norm)
                    for e in np.eye(a.shape[1]) * 0.01
                ],
                1,
            )
            / 0.02
        )
        alive = {
            name: int((first_layer(t, name, x, norm) > 0).any(0).sum())
            for name, x in (("actor.online", x_actor), ("critic0.online", x_critic))
        }
        width = t["actor.online.head.layers.0.bias"].shape[0]
        print(
            f"{run}: first-layer units positive on some frame: actor {alive['actor.online']} of {width}, "
            f"critic {alive['critic0.online']} of {t['critic0.online.head.layers.0.bias'].shape[0]}; "
            f"{len({tuple(r) for r in np.round(a, 2)})} distinct actions over {FRAMES} frames "
            f"(head_norm {norm}); actor pre-tanh mean |z| {np.abs(z).mean():.2f}, max {np.abs(z).max():.2f}; "
            f"critic mean |dQ/da| {np.abs(slope).mean():.3f}"
        )


if __name__ == "__main__":
    main()
