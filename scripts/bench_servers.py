"""Benchmark: the Rust server (env-server-rs) against the Python server against an
HTTP floor against a loopback TCP floor against in-process gymnasium, side by side
in one run.

Single-step round trip (CartPole-v1, one instance) and 64-copy vector env-steps/s,
the servers driven by the same Rust client (protocol/examples/bench_client.rs),
rounds interleaved so that each ratio is taken within a round. The HTTP floor is
env-server-rs/examples/http_floor.rs: the same axum, hyper and tokio answering with
fixed bodies of env-server-rs's sizes, no env, no checks, in a multi-thread and a
current-thread runtime. For each single-step run the server's CPU time per request
is read from /proc (utime+stime of /proc/PID/stat, and the threads' schedstat run
time, which has nanoseconds instead of 10 ms ticks). `--rust-baseline BIN` adds
another env-server-rs binary (an older build copied aside) as a row of its own.
Writes its section of docs/BENCHMARKS.md and the raw results to
docs/results/bench-servers.json.

    make bench-servers          # = .venv/bin/python scripts/bench_servers.py
    .venv/bin/python scripts/bench_servers.py --quick       # a smoke run, seconds
    .venv/bin/python scripts/bench_servers.py --from-json docs/results/bench-servers.json
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import bench  # scripts/bench.py: servers, client runs, in-process loops, the floor
import doc_sections
import machine
import numpy as np
from procs import python_server  # scripts/procs.py

ROOT = bench.ROOT
RUST_SERVER = Path(os.environ.get("ENV_SERVER_RS") or ROOT / "target" / "release" / "env-server-rs")
HTTP_FLOOR = ROOT / "target" / "release" / "examples" / "http_floor"
OUT_MD = ROOT / "docs" / "BENCHMARKS.md"
OUT_JSON = ROOT / "docs" / "results" / "bench-servers.json"
SECTION = "server-comparison"

TARGET_SINGLE_FLOOR_X = 1.25  # Rust single-step p50 <= 1.25x the loopback floor's p50
TARGET_SINGLE_HTTP_FLOOR_X = 1.1  # Rust single-step p50 <= 1.1x the faster HTTP floor's
TARGET_VECTOR_VS_PYTHON_X = 10.0  # Rust 64-copy env-steps/s >= 10x the Python server's
HTTP_FLOORS = ("floor_mt", "floor_ct")


def server_cpu_s(pid: int) -> dict:
    """The process's CPU seconds so far: utime+stime (clock ticks) and its live threads'
    schedstat run time (nanoseconds)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    run_ns = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                run_ns += int(f.read().split()[0])
        except OSError:
            pass  # a thread that just ended
    return {"stat": (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"), "sched": run_ns / 1e9}


def single_with_server_cpu(pid: int, url: str, steps: int) -> dict:
    """A single-step client run's result with the server's CPU microseconds per request
    added: over its warmup and timed steps, their resets, the create, first reset and
    delete (the warmup's resets, about one in 20 steps, are not counted)."""
    warmup = max(50, steps // 20)
    before = server_cpu_s(pid)
    out = bench.run_client(["single", "--url", url, "--steps", str(steps), "--warmup", str(warmup)])
    after = server_cpu_s(pid)
    n = out["steps"] + out["resets"] + warmup + 3
    out["server_cpu_us"] = (after["sched"] - before["sched"]) / n * 1e6
    out["server_cpu_stat_us"] = (after["stat"] - before["stat"]) / n * 1e6
    return out


def faster_http_floor(series: dict) -> list[dict] | None:
    """Round by round, the HTTP floor row with the lower single-step p50."""
    floors = [series.get(k, []) for k in HTTP_FLOORS]
    if not all(floors) or len({len(f) for f in floors}) != 1 or any("error" in d for f in floors for d in f):
        return None
    return [min(pair, key=lambda d: d["p50_us"]) for pair in zip(*floors)]


def ratios(series: dict, num: str, den: str, key: str) -> list[float] | None:
    """num / den of `key`, round by round."""
    a, b = series.get(num, []), series.get(den, [])
    if not a or len(a) != len(b) or any("error" in d for d in a + b):
        return None
    return [x[key] / y[key] for x, y in zip(a, b)]


def evaluate(series: dict) -> list[dict]:
    single = ratios(series, "rust_single", "floor", "p50_us")
    faster = faster_http_floor(series)
    http = ratios({**series, "http_floor": faster}, "rust_single", "http_floor", "p50_us") if faster else None
    vector = ratios(series, "rust_vector", "python_vector", "env_steps_per_s")
    out = []
    for name, values, target, better in [
        (
            f"Rust single-step p50 <= {TARGET_SINGLE_HTTP_FLOOR_X}x the faster HTTP floor's",
            http,
            TARGET_SINGLE_HTTP_FLOOR_X,
            "low",
        ),
        (f"Rust single-step p50 <= {TARGET_SINGLE_FLOOR_X}x the TCP floor", single, TARGET_SINGLE_FLOOR_X, "low"),
        (
            f"Rust 64-copy env-steps/s >= {TARGET_VECTOR_VS_PYTHON_X}x the Python server's",
            vector,
            TARGET_VECTOR_VS_PYTHON_X,
            "high",
        ),
    ]:
        if values is None:
            out.append({"target": name, "measured": "not measured", "met": None})
            continue
        m = float(np.median(values))
        met = m <= target if better == "low" else m >= target
        out.append(
            {
                "target": name,
                "measured": f"{m:.2f}x (median of {len(values)} rounds: " + ", ".join(f"{v:.2f}" for v in values) + ")",
                "met": met,
                "median": m,
            }
        )
    return out


def write_markdown(r: dict, path: Path, json_path: Path) -> None:
    c = r["combined"]
    f = bench.fmt
    L = ["## Rust server against the Python server", ""]
    m = r["machine"]
    link = os.path.relpath(json_path, path.parent)
    L.append(
        f"`{r['command']}`, {m['date']}, on {m['cpu']} ({m['nproc']} CPUs, git {m['git']}); "
        f"{r['rounds']} rounds interleaved, each row the median over the rounds; raw results in "
        f"[{link}]({link})."
    )
    L.append("")
    L.append(
        "| row | what | single step p50 (us) | p99 (us) | x TCP floor | server CPU per request (us) "
        "| 64-copy env-steps/s | x Python server |"
    )
    L.append("|---|---|---:|---:|---:|---:|---:|---:|")
    floor = c["floor"].get("p50_us")
    py_vec = c["python_vector"].get("env_steps_per_s")
    rows = [
        ("TCP floor", "1-byte TCP loopback ping-pong, 2 processes (no HTTP, no env)", "floor", None),
        (
            "HTTP floor, multi-thread",
            "http_floor: axum, fixed bodies of env-server-rs's sizes, no env or checks; tokio multi-thread",
            "floor_mt",
            None,
        ),
        ("HTTP floor, current-thread", "the same on a current-thread runtime", "floor_ct", None),
        ("in-process", "gymnasium CartPole-v1 / SyncVectorEnv, no wire", "inproc_single", "inproc_vector"),
        ("Python server", "env_server (uvicorn), Rust client", "python_single", "python_vector"),
        ("Rust server", "env-server-rs (axum), Rust client", "rust_single", "rust_vector"),
    ]
    if c.get("rust_before_single"):
        what = f"env-server-rs as of {r.get('rust_baseline', 'an older build')}, same client"
        rows.append(("Rust server, before", what, "rust_before_single", "rust_before_vector"))
    for name, what, s, v in rows:
        sd, vd = c.get(s, {}), c.get(v, {}) if v else {}
        p50 = sd.get("p50_us")
        x_floor = f"{p50 / floor:.2f}" if p50 and floor and s != "inproc_single" else ""
        eps = vd.get("env_steps_per_s")
        x_py = f"{eps / py_vec:.2f}" if eps and py_vec else ""
        cpu = f(sd.get("server_cpu_us"), 1)
        L.append(
            f"| {name} | {what} | {f(p50, 1)} | {f(sd.get('p99_us'), 1)} | {x_floor} | {cpu} | {f(eps)} | {x_py} |"
        )
    L.append("")
    L.append("| target | measured | met |")
    L.append("|---|---|---|")
    for t in r["targets"]:
        L.append(
            f"| {t['target']} | {t['measured']} | {dict([(True, 'yes'), (False, 'no'), (None, 'failed')])[t['met']]} |"
        )
    L.append("")
    L.append(
        "Both servers serve CartPole-v1 on one instance (single) and one 64-copy vector instance "
        "(`sync`, next-step autoreset) to the same client; the Rust one steps its native port of "
        "gymnasium's CartPole. The ratios are per round, then the median. Server CPU per request: "
        "the server's threads' run time over a single-step run (its warmup, steps and resets, "
        "create and delete included) divided by its requests, the median over the rounds "
        "(from /proc/PID/task/*/schedstat; utime+stime of /proc/PID/stat, in 10 ms ticks, is "
        "in the JSON as `server_cpu_stat_us`)."
    )
    single_met = next((t["met"] for t in r["targets"] if "HTTP floor" in t["target"]), None)
    if single_met is False:
        L.append("")
        L.append(
            "Where the single step's time goes, and what was tried against it: "
            "[notes/rust-server-latency.md](notes/rust-server-latency.md)."
        )
    doc_sections.write_section(path, SECTION, "scripts/bench_servers.py", L, doc_sections.BENCHMARKS_INTRO)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description="Rust vs Python env-server benchmark")
    ap.add_argument("--single-steps", type=int, default=20_000, help="in total over the rounds")
    ap.add_argument("--vector-steps", type=int, default=2_000, help="requests, in total over the rounds")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="a smoke run (numbers not meaningful)")
    ap.add_argument("--no-build", action="store_true", help="expect the client and the server built")
    ap.add_argument("--out", type=Path, default=OUT_MD)
    ap.add_argument("--json", type=Path, default=OUT_JSON)
    doc_sections.add_from_json(ap)
    ap.add_argument("--log-dir", type=Path, default=ROOT / "target" / "bench-logs")
    ap.add_argument(
        "--rust-baseline",
        type=Path,
        default=None,
        metavar="BIN",
        help="another env-server-rs binary (e.g. the previous build copied aside) to run as a row",
    )
    ap.add_argument("--rust-baseline-name", default=None, help="what the baseline is, for the page")
    a = ap.parse_args(argv)
    if a.from_json:
        r = json.loads(a.from_json.read_text())
        write_markdown(r, a.out, a.json)
        return 0
    if a.quick:
        a.single_steps, a.vector_steps, a.rounds = 1_000, 100, 2
    if not a.no_build:
        for target in (
            ["-p", "protocol", "--example", "bench_client"],
            ["-p", "env-server-rs", "--bin", "env-server-rs", "--example", "http_floor"],
        ):
            subprocess.run(["cargo", "build", "--release", "-q", *target], cwd=ROOT, check=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    servers = {
        "python": [*python_server("warning"), "--host", "127.0.0.1"],
        "rust": [
            str(RUST_SERVER),
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--log-level",
            "warn",
            "--exit-with-parent",
        ],
    }
    if a.rust_baseline:
        servers["rust_before"] = [str(a.rust_baseline), *servers["rust"][1:]]
    # Single steps only: the floor's fixed step answer is a single env's.
    floors = {
        "floor_mt": [str(HTTP_FLOOR), "--runtime", "multi-thread"],
        "floor_ct": [str(HTTP_FLOOR), "--runtime", "current-thread"],
    }
    procs, urls = {}, {}
    series: dict[str, list] = {
        k: []
        for k in (
            "floor",
            *floors,
            "inproc_single",
            *(f"{name}_single" for name in servers),
            "inproc_vector",
            *(f"{name}_vector" for name in servers),
        )
    }
    t_start = time.monotonic()
    try:
        for name, cmd in {**servers, **floors}.items():
            procs[name], urls[name] = bench.start_server(cmd, f"{name}-server", a.log_dir, env=env)
            bench.log(f"{name} server at {urls[name]}")
        k = a.rounds
        steps, vsteps = a.single_steps // k, a.vector_steps // k
        for i in range(k):
            bench.log(f"round {i + 1}/{k}")
            series["floor"].append(bench.bench_loopback_floor(steps))
            series["inproc_single"].append(bench.bench_inprocess_single(steps, warmup=max(200, steps // 20)))
            series["inproc_vector"].append(
                bench.bench_inprocess_vector(a.num_envs, vsteps, warmup=max(20, vsteps // 20))
            )
            for name in floors:
                series[name].append(single_with_server_cpu(procs[name].pid, urls[name], steps))
            for name in servers:
                series[f"{name}_single"].append(single_with_server_cpu(procs[name].pid, urls[name], steps))
                series[f"{name}_vector"].append(
                    bench.run_client(
                        ["vector", "--url", urls[name], "--num-envs", str(a.num_envs), "--steps", str(vsteps)]
                    )
                )
            for key, rounds in series.items():
                bench.log(f"   {key}: {rounds[-1]}")
    finally:
        for p in procs.values():
            bench.stop(p)
    r = {
        "command": shlex.join(["scripts/bench_servers.py", *argv]),
        "machine": {**bench.machine_info(), "loadavg_end": machine.loadavg()},
        "rounds": a.rounds,
        **({"rust_baseline": a.rust_baseline_name or str(a.rust_baseline)} if a.rust_baseline else {}),
        "series": series,
        "combined": {key: bench.combine(rounds) for key, rounds in series.items()},
        "targets": evaluate(series),
        "elapsed_s": round(time.monotonic() - t_start, 1),
    }
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(r, indent=1) + "\n")
    write_markdown(r, a.out, a.json)
    for t in r["targets"]:
        bench.log(f"{ {True: 'MET    ', False: 'NOT MET', None: 'FAILED '}[t['met']] } {t['target']}: {t['measured']}")
    return 1 if any(t["met"] is None for t in r["targets"]) else 0


if __name__ == "__main__":
    sys.exit(main())
