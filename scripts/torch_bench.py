"""What the PyTorch twins of the Rust benches share (scripts/bench_*_torch.py).

The flags (--threads, --iters), torch's thread count and seed, the timing loop
and the p50 / mean / p90 of its samples. Each script keeps its own output
line: their units and columns differ, and scripts/bench_agent.py parses one.
"""

import argparse
import statistics
import time

import torch


def parser(iters: int) -> argparse.ArgumentParser:
    """--threads (default 1; the Rust bench's RAYON_NUM_THREADS) and --iters (default iters)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=iters)
    return ap


def start(ap: argparse.ArgumentParser) -> argparse.Namespace:
    """Parse ap's flags, then set torch's thread count from them and its seed to 0."""
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    return args


def header(bench: str, details: str) -> None:
    """The first line of the output: torch's version, the bench, the threads, then details."""
    print(f"torch {torch.__version__} {bench} bench: threads {torch.get_num_threads()}, {details}")


def time_calls(fn, inputs: list, warmup: int, iters: int) -> tuple[list[float], list[float]]:
    """Call fn on inputs in turn, warmup + iters times; the wall-clock and on-CPU seconds
    (`time.process_time_ns()`, all threads) of each call after the warm-up."""
    wall, cpu = [], []
    for i in range(warmup + iters):
        c = time.process_time_ns()
        t = time.perf_counter()
        fn(inputs[i % len(inputs)])
        if i >= warmup:
            wall.append(time.perf_counter() - t)
            cpu.append((time.process_time_ns() - c) * 1e-9)
    return wall, cpu


def summary(samples: list[float]) -> tuple[float, float, float]:
    """p50, mean and p90 of samples (a percentile is the sample at that rank, rounded down)."""
    s = sorted(samples)
    p = lambda q: s[int((len(s) - 1) * q)]  # noqa: E731
    return p(0.5), statistics.fmean(s), p(0.9)
