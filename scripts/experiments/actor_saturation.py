"""Is a DDPG / TD3 actor stuck at its action bounds? Loads the online actor
(an MLP) from each run's latest checkpoint, feeds it 1,000 random
observations (standard normal, times 0.5) and prints the mean |tanh output|,
the share of outputs past 0.99, and how many distinct sign patterns the
actions take: one pattern means one action for every state, a policy whose
tanh has saturated and whose gradient has vanished.

    .venv/bin/python scripts/experiments/actor_saturation.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import json
import struct
from pathlib import Path

import numpy as np
import sweep


def load_safetensors(path: Path) -> dict[str, np.ndarray]:
    """The f32 tensors of a safetensors file (8-byte header length, JSON header, data)."""
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for name, meta in header.items():
        if name == "__metadata__" or meta["dtype"] != "F32":
            continue
        start, end = meta["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + start : 8 + n + end], dtype=np.float32).reshape(meta["shape"])
    return out


def layer_norm(h: np.ndarray) -> np.ndarray:
    """Each row to zero mean and unit variance (the agent's `head_norm` layer, eps 1e-5)."""
    return (h - h.mean(1, keepdims=True)) / np.sqrt(h.var(1, keepdims=True) + 1e-5)


def mlp(t: dict[str, np.ndarray], prefix: str, x: np.ndarray, norm: bool = False) -> np.ndarray:
    """The linear outputs of the MLP `{prefix}.layers.{i}` for the rows of `x`: ReLU
    between layers, the first hidden layer LayerNorm then tanh with `norm`."""
    n = sum(1 for k in t if k.startswith(f"{prefix}.layers.") and k.endswith(".weight"))
    if not n:
        raise ValueError(f"no layers under {prefix}")
    for i in range(n):
        x = x @ t[f"{prefix}.layers.{i}.weight"].T + t[f"{prefix}.layers.{i}.bias"]
        if i < n - 1:
            x = np.tanh(layer_norm(x)) if i == 0 and norm else np.maximum(x, 0.0)
    return x


def actor_actions(t: dict[str, np.ndarray], prefix: str, x: np.ndarray, norm: bool = False) -> np.ndarray:
    """The tanh actions of the actor MLP `{prefix}` (see `mlp`)."""
    return np.tanh(mlp(t, prefix, x, norm))


def latest_learner(run: Path) -> Path:
    ckpt = sweep.latest_checkpoint(run)
    return next(p for p in (ckpt / "ddpg.safetensors", ckpt / "td3.safetensors") if p.exists())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    args = ap.parse_args()
    for run in args.runs:
        t = load_safetensors(latest_learner(run))
        width = t["actor.online.layers.0.weight"].shape[1]
        obs = np.random.default_rng(0).normal(size=(1000, width)).astype(np.float32) * 0.5
        x = actor_actions(t, "actor.online", obs)
        patterns = len({tuple(r) for r in np.sign(x).astype(int)})
        mean = ", ".join(f"{v:+.2f}" for v in x.mean(0))
        print(
            f"{run}: mean |a| {np.abs(x).mean():.3f}, |a| > 0.99 in {(np.abs(x) > 0.99).mean():.1%}, "
            f"{patterns} distinct sign pattern(s), mean action [{mean}]"
        )


if __name__ == "__main__":
    main()
