"""One periodic evaluation of a trained checkpoint, two binaries: OLD (the
sequential evaluation: one single instance, one request per step) against
NEW (lockstep: one vector instance of one copy per episode). Both play
`agent eval --episodes 20 --seed 1000000000` (training's eval_episodes and
seed offset) against the same env-server, in interleaved rounds.

Usage (from the repository root; OLD and NEW are built `agent` binaries):

    .venv/bin/python scripts/bench_eval.py OLD NEW CHECKPOINT [--rounds 3]

Prints, per binary, the returns' mean, the env requests one evaluation
makes (resets + steps: OLD steps every episode to its end, NEW steps all
copies together until the longest ends) and the median wall time of the
`agent eval` process (start, load, create, play, close).
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import time
import urllib.request

EPISODES = 20
SEED = 1_000_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def evaluate(binary: str, checkpoint: str, url: str) -> tuple[float, list[float]]:
    cmd = [
        binary,
        "eval",
        "--checkpoint",
        checkpoint,
        "--episodes",
        str(EPISODES),
        "--seed",
        str(SEED),
        "--json",
        "--env-url",
        url,
    ]
    start = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    seconds = time.perf_counter() - start
    return seconds, json.loads(out.strip().splitlines()[-1])["returns"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("checkpoint")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen(
        [sys.executable, "-m", "env_server", "serve", "--port", str(port), "--log-level", "warning"]
    )
    try:
        for _ in range(100):
            try:
                urllib.request.urlopen(url + "/v1/health", timeout=1)
                break
            except OSError:
                time.sleep(0.1)
        times: dict[str, list[float]] = {"old": [], "new": []}
        returns: dict[str, list[float]] = {}
        for _ in range(args.rounds):
            for name in ("old", "new"):
                seconds, rs = evaluate(getattr(args, name), args.checkpoint, url)
                times[name].append(seconds)
                returns[name] = rs
        if returns["old"] != returns["new"]:
            print(f"the returns differ: {returns}", file=sys.stderr)
            return 1
        lengths = returns["new"]  # CartPole pays 1 a step: a return is a length
        requests = {"old": EPISODES + round(sum(lengths)), "new": 1 + round(max(lengths))}
        print(
            f"{EPISODES} episodes, mean return {statistics.mean(lengths):.1f}, "
            f"longest {max(lengths):.0f} steps, {args.rounds} rounds"
        )
        for name in ("old", "new"):
            print(
                f"{name}: {requests[name]} env requests, median {statistics.median(times[name]):.2f} s "
                f"(all: {', '.join(f'{t:.2f}' for t in times[name])})"
            )
        return 0
    finally:
        server.terminate()
        server.wait()


if __name__ == "__main__":
    sys.exit(main())
