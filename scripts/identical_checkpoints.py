"""Do two agent binaries train the same nets? Seeded short runs of every
family with every sampler it had before the redesign (CartPole, Pendulum,
and the grasp tasks from 42x42 pixels), once with each binary, then the
learner files' tensors compared name by name, byte for byte.

Usage (from the repository root; OLD and NEW are built `agent` binaries,
copied aside so that rebuilding does not change them under the runs):

    .venv/bin/python scripts/identical_checkpoints.py OLD NEW [--out DIR] [--only PREFIX ...]

Exits non-zero if any tensor differs. Header metadata is not compared (it
records the binary's own format).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

QUIET = ["--set", "eval_interval=0", "--set", "checkpoint_interval=0"]
PIXELS = [
    "--preset",
    "robotic-grasping",
    "--steps",
    "700",
    "--episodes",
    "0",
    "--set",
    "pixel_size=42",
    "--set",
    "learning_starts=300",
    "--set",
    "buffer_size=2000",
    "--set",
    "batch_size=32",
    "--set",
    "eval_episodes=2",
    *QUIET,
]
#: name -> the run's arguments (after `train --seed 3`).
RUNS = {
    **{
        f"cp-{a}": ["--algo", a, "--env", "CartPole-v1", "--steps", "3000", *QUIET]
        for a in ("dqn", "per-dqn", "bt-dqn", "bt-per-dqn")
    },
    **{
        f"pend-{a}": ["--algo", a, "--env", "Pendulum-v1", "--steps", "2100", *QUIET]
        for a in ("ddpg", "per-ddpg", "bt-ddpg", "td3", "bt-td3")
    },
    "px-bt-dqn": [*PIXELS, "--env", "RobotGraspDiscrete-v0", "--algo", "bt-dqn"],
    "px-bt-ddpg": [
        *PIXELS,
        "--algo",
        "bt-ddpg",
        "--set",
        "shared_encoder=true",
        "--set",
        "head_norm=true",
        "--set",
        "random_shift=2",
        "--set",
        "action_l2=0.01",
    ],
    "px-bt-td3": [*PIXELS, "--algo", "bt-td3"],
    "px-td3-shared": [*PIXELS, "--algo", "td3", "--set", "shared_encoder=true"],
}


def tensors(path: Path) -> dict[str, bytes]:
    """A safetensors file's tensors as raw bytes, by name."""
    data = path.read_bytes()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8 : 8 + n])
    header.pop("__metadata__", None)
    return {k: data[8 + n + v["data_offsets"][0] : 8 + n + v["data_offsets"][1]] for k, v in header.items()}


def learner_file(run: Path) -> Path:
    latest = (run / "checkpoints" / "latest").read_text().strip()
    return next((run / "checkpoints" / latest).glob("*.safetensors"))


def synchronous(agent: Path) -> list[str]:
    """`--overlap off` for a binary that has it: the synchronous loop is the
    one every binary before it ran, whatever its default."""
    help_text = subprocess.run([str(agent), "train", "--help"], capture_output=True, text=True).stdout
    return ["--overlap", "off"] if "--overlap" in help_text else []


def train(agent: Path, name: str, out: Path) -> Path:
    run = out / name
    if not (run / "done").exists():
        out.mkdir(parents=True, exist_ok=True)
        cmd = [str(agent), "train", "--run-dir", str(run), "--seed", "3", *RUNS[name], *synchronous(agent)]
        with (out / f"{name}.log").open("w") as log:
            env = {**os.environ, "RAYON_NUM_THREADS": "1"}
            subprocess.run(cmd, check=True, stdout=log, stderr=log, env=env)
        (run / "done").touch()
    return run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--out", type=Path, default=Path("/tmp/identical-checkpoints"))
    ap.add_argument(
        "--only", nargs="+", metavar="PREFIX", help="run only the runs whose name starts with one of these (e.g. px-)"
    )
    args = ap.parse_args()
    names = [n for n in RUNS if not args.only or n.startswith(tuple(args.only))]
    if not names:
        ap.error(f"no run starts with {args.only}; runs: {', '.join(RUNS)}")
    differ = 0
    for name in names:
        a = tensors(learner_file(train(args.old, name, args.out / "old")))
        b = tensors(learner_file(train(args.new, name, args.out / "new")))
        same = a.keys() == b.keys() and all(a[k] == b[k] for k in a)
        print(f"{name:16s} {len(a):3d} tensors  {'identical' if same else 'DIFFER'}", flush=True)
        differ += not same
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
