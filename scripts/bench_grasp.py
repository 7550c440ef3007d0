"""Steps per second of the project's grasp task: state only, with 84x84 camera frames, and through a server.

    .venv/bin/python scripts/bench_grasp.py                 # RobotGrasp-v0
    .venv/bin/python scripts/bench_grasp.py --env RobotGraspDiscrete-v0 --steps 500

Random actions, resets at episode ends. "pixels" goes through the server's own
observation wrappers (catalog + pixels.py) in-process; "server pixels" is a
RemoteEnv on a local `env_server serve` (HTTP, base64 frames). Prints one JSON
line per measurement. The figures in docs/ENVIRONMENTS.md come from this.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import bench  # scripts/bench.py: start_server, stop  # noqa: E402
import machine  # scripts/machine.py  # noqa: E402
from env_server.catalog import Catalog, ObservationConfig  # noqa: E402
from env_server.client import RemoteEnv  # noqa: E402


def steps_per_second(env, steps: int, seed: int = 0) -> float:
    env.action_space.seed(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="RobotGrasp-v0")
    parser.add_argument("--steps", type=int, default=2000, help="steps per measurement")
    parser.add_argument("--no-server", action="store_true", help="skip the measurement through a server")
    args = parser.parse_args(argv)

    entry = Catalog().get(args.env)
    runs = {"state": ObservationConfig(), "pixels 84x84x3": ObservationConfig(mode="pixels")}
    results = {
        name: steps_per_second(entry.make(entry.validate_kwargs({}), config), args.steps)
        for name, config in runs.items()
    }
    if not args.no_server:
        proc, url = bench.start_server(
            [sys.executable, "-m", "env_server", "serve", "--port", "0"],
            "grasp",
            Path(tempfile.mkdtemp(prefix="bench_grasp-")),
        )
        try:
            remote = RemoteEnv(args.env, url=url, observation={"mode": "pixels"})
            results["server pixels 84x84x3"] = steps_per_second(remote, args.steps)
        finally:
            bench.stop(proc)
    for name, rate in results.items():
        print(
            json.dumps(
                {
                    "env": args.env,
                    "run": name,
                    "steps": args.steps,
                    "steps_per_s": round(rate, 1),
                    "cpu": machine.cpu_model(),
                    "cpus": os.cpu_count(),
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
