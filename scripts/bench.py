"""Benchmark: in-process gymnasium vs env-server (through the Rust client) vs
a gym-http-api style Flask baseline, side by side in one run.

Writes its section of docs/BENCHMARKS.md (tables, commands, machine) and
the raw results, every round and measurement, to
docs/results/bench-env-server.json, which the section links; it also prints
them as JSON on stdout.

    make bench            # = .venv/bin/python scripts/bench.py
    .venv/bin/python scripts/bench.py --quick      # a smoke run, seconds
    .venv/bin/python scripts/bench.py --no-build   # expect the example built
    .venv/bin/python scripts/bench.py --from-json docs/results/bench-env-server.json
                          # rewrite the section from saved results, measuring nothing

The machine is shared and noisy, so the numbers that matter are the ratios,
all taken in this one run on the same machine; client and server run side by
side on it (no pinning).
"""

from __future__ import annotations

import argparse
import atexit
import base64
import datetime as _dt
import json
import os
import platform
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from importlib import metadata
from pathlib import Path

import doc_sections  # scripts/doc_sections.py
import machine  # scripts/machine.py
import numpy as np
from procs import python_server  # scripts/procs.py

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / "target" / "release" / "examples" / "bench_client"
OUT_MD = ROOT / "docs" / "BENCHMARKS.md"
#: The raw results; the page links them instead of holding them.
OUT_JSON = ROOT / "docs" / "results" / "bench-env-server.json"
READY = re.compile(r"listening on (http://\S+)")

# Targets (see the table in BENCHMARKS.md).
TARGET_VECTOR_FRACTION = 0.50  # remote 64-copy env-steps/s >= 50% of in-process SyncVectorEnv
TARGET_SINGLE_P50_X = 25.0  # remote single-step p50 <= 25x in-process step p50
TARGET_VS_FLASK_X = 5.0  # our single-step steps/s >= 5x Flask's
TARGET_B64_MS = 0.3  # base64 encoding of one 84x84x3 uint8 frame < 0.3 ms


# --------------------------------------------------------------------------- helpers


def pct(samples_ns, q: float) -> float:
    """The q-th percentile of nanosecond samples, in microseconds (nearest rank)."""
    a = np.sort(np.asarray(samples_ns, dtype=np.int64))
    i = min(len(a) - 1, int(len(a) * q / 100.0))
    return float(a[i]) / 1000.0


def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


_children: list[subprocess.Popen] = []


def _kill_children(*_args) -> None:
    for p in list(_children):
        stop(p)


atexit.register(_kill_children)


def _on_signal(signum, _frame):
    _kill_children()
    sys.exit(128 + signum)


signal.signal(signal.SIGTERM, _on_signal)
signal.signal(signal.SIGHUP, _on_signal)


def start_server(argv: list[str], name: str, log_dir: Path, env=None, timeout: float = 90.0):
    """Start a server subprocess and wait for its readiness line; return (proc, url)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    err = open(log_dir / f"{name}.stderr.log", "wb")
    proc = subprocess.Popen(
        argv,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=err,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    _children.append(proc)
    found: dict[str, str] = {}
    ready = threading.Event()

    def drain():  # read stdout to the end so the server never blocks on it
        with open(log_dir / f"{name}.stdout.log", "wb") as out:
            for line in proc.stdout:
                out.write(line)
                out.flush()
                if not ready.is_set():
                    m = READY.search(line.decode("utf-8", "replace"))
                    if m:
                        found["url"] = m.group(1)
                        ready.set()
        ready.set()

    threading.Thread(target=drain, daemon=True).start()
    if not ready.wait(timeout) or "url" not in found:
        stop(proc)
        tail = (log_dir / f"{name}.stderr.log").read_text(errors="replace")[-3000:]
        raise RuntimeError(f"{name} did not get ready (exit {proc.returncode}):\n{tail}")
    return proc, found["url"]


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)  # lets a profiler write its file
            proc.wait(5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(5)
    if proc in _children:
        _children.remove(proc)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (Linux /proc), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def run_client(args: list[str], timeout: float = 300.0) -> dict:
    cmd = [str(CLIENT), *args]
    log("$ " + " ".join(shlex.quote(c) for c in cmd))
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"bench_client {args[0]} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1]
    return json.loads(line)


# --------------------------------------------------------------------------- in-process


def bench_inprocess_single(steps: int, warmup: int, seed: int = 0) -> dict:
    import gymnasium

    env = gymnasium.make("CartPole-v1")  # default wrappers (TimeLimit, OrderEnforcing, checker)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    lat = np.empty(steps, dtype=np.int64)
    clock = time.perf_counter_ns
    sample = env.action_space.sample
    step = env.step
    for _ in range(warmup):
        _, _, term, trunc, _ = step(sample())
        if term or trunc:
            env.reset()
    t0 = clock()
    for i in range(steps):
        a = sample()
        s = clock()
        _, _, term, trunc, _ = step(a)
        lat[i] = clock() - s
        if term or trunc:
            env.reset()
    wall = (clock() - t0) / 1e9
    env.close()
    return {"steps": steps, "steps_per_s": steps / wall, "p50_us": pct(lat, 50), "p99_us": pct(lat, 99)}


def bench_inprocess_vector(num_envs: int, steps: int, warmup: int, seed: int = 0) -> dict:
    import gymnasium

    envs = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("CartPole-v1") for _ in range(num_envs)])
    envs.action_space.seed(seed)
    envs.reset(seed=seed)
    lat = np.empty(steps, dtype=np.int64)
    clock = time.perf_counter_ns
    for _ in range(warmup):
        envs.step(envs.action_space.sample())
    t0 = clock()
    for i in range(steps):
        a = envs.action_space.sample()
        s = clock()
        envs.step(a)
        lat[i] = clock() - s
    wall = (clock() - t0) / 1e9
    envs.close()
    return {
        "num_envs": num_envs,
        "requests": steps,
        "env_steps_per_s": num_envs * steps / wall,
        "requests_per_s": steps / wall,
        "p50_us": pct(lat, 50),
        "p99_us": pct(lat, 99),
    }


def bench_inprocess_pixels(steps: int, warmup: int, size: int = 84, seed: int = 0) -> dict:
    """Reference only: step + render + resize to 84x84 in-process (what a pixel
    observation costs the server before any encoding)."""
    import gymnasium

    try:
        import cv2
    except ImportError:  # pragma: no cover
        cv2 = None
    env = gymnasium.make("CartPole-v1", render_mode="rgb_array")
    env.action_space.seed(seed)
    env.reset(seed=seed)
    lat = np.empty(steps, dtype=np.int64)
    clock = time.perf_counter_ns

    def one():
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        frame = env.render()
        if cv2 is not None:
            frame = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
        if term or trunc:
            env.reset()
        return frame

    for _ in range(warmup):
        one()
    t0 = clock()
    for i in range(steps):
        s = clock()
        one()
        lat[i] = clock() - s
    wall = (clock() - t0) / 1e9
    env.close()
    return {"steps": steps, "steps_per_s": steps / wall, "p50_us": pct(lat, 50), "p99_us": pct(lat, 99)}


def _server_encoder():
    """The server's own tensor encoder from env_server.tensors, whatever it is called."""
    from env_server import tensors

    names = ["encode_tensor", "encode", "to_wire", "tensor_to_json", "encode_array", "array_to_tensor", "to_json"]
    for name in names:
        fn = getattr(tensors, name, None)
        if callable(fn):
            break
    else:
        cands = [n for n in dir(tensors) if "encode" in n.lower() and callable(getattr(tensors, n))]
        if not cands:
            raise RuntimeError(f"no encoder found in env_server.tensors: {dir(tensors)}")
        name, fn = cands[0], getattr(tensors, cands[0])
    import inspect

    params = inspect.signature(fn).parameters
    frame = np.zeros((84, 84, 3), np.uint8)
    # Ask for the base64 form explicitly when the encoder takes an encoding argument.
    for kw in ("encoding", "tensor_encoding", "mode"):
        if kw in params:
            try:
                out = fn(frame, **{kw: "base64"})
                if isinstance(out, dict) and "b64" in out:
                    return f"env_server.tensors.{name}(frame, {kw}='base64')", lambda a, kw=kw: fn(a, **{kw: "base64"})
            except Exception:
                pass
    out = fn(frame)
    if not (isinstance(out, dict) and "b64" in out):
        raise RuntimeError(f"env_server.tensors.{name} did not give a b64 tensor: {str(out)[:200]}")
    return f"env_server.tensors.{name}(frame)", fn


def bench_encoding(reps: int) -> dict:
    import orjson

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, size=(84, 84, 3), dtype=np.uint8)
    clock = time.perf_counter_ns
    out: dict = {"frame": "uint8 [84, 84, 3], random", "reps": reps}
    cands: dict = {}
    try:
        label, enc = _server_encoder()
        body = orjson.dumps(enc(frame))
        # Round-trip check: the b64 really is the frame.
        assert base64.b64decode(orjson.loads(body)["b64"]) == frame.tobytes()
        out["server_encoder"] = label
        out["server_b64_bytes"] = len(body)
        cands["server_b64"] = lambda: enc(frame)
        cands["server_b64_dumps"] = lambda: orjson.dumps(enc(frame))
    except Exception as e:  # report, don't hide
        out["server_encoder_error"] = f"{type(e).__name__}: {e}"
    # Plain base64 of the raw bytes, for reference (the floor for any b64 encoder).
    cands["plain_b64"] = lambda: base64.b64encode(frame.tobytes()).decode("ascii")
    # Nested JSON lists, the gym-http-api way (tolist + stdlib json as Flask's jsonify).
    cands["nested_list_json"] = lambda: json.dumps(frame.tolist())
    cands["nested_list_orjson"] = lambda: orjson.dumps(frame.tolist())
    out["nested_list_bytes"] = len(json.dumps(frame.tolist(), separators=(",", ":")))
    # Round-robin within each group, so that a slow spell of the machine hits them all alike;
    # the nested lists (tens of thousands of Python ints each) go apart, not to evict the caches
    # of the base64 ones.
    for group in ([k for k in cands if not k.startswith("nested")], [k for k in cands if k.startswith("nested")]):
        lat = {k: np.empty(reps, dtype=np.int64) for k in group}
        for i in range(-max(10, reps // 10), reps):
            for k in group:
                fn = cands[k]
                s = clock()
                fn()
                if i >= 0:
                    lat[k][i] = clock() - s
        for k, v in lat.items():
            out[k] = {"p50_us": pct(v, 50), "p99_us": pct(v, 99)}
    return out


# --------------------------------------------------------------------------- report


def machine_info() -> dict:
    def ver(pkg):
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    def cmd(*argv):
        try:
            return subprocess.run(argv, capture_output=True, text=True, timeout=30).stdout.strip()
        except Exception:
            return None

    gib = machine.memory_gib()
    return {
        "loadavg_start": machine.loadavg(),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(),
        "cpu": machine.cpu_model(),
        "memory": None if gib is None else f"{gib:.1f} GiB",
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": ver("gymnasium"),
        "orjson": ver("orjson"),
        "uvicorn": ver("uvicorn"),
        "flask": ver("flask"),
        "werkzeug": ver("werkzeug"),
        "env-server": ver("env-server"),
        "rustc": cmd("rustc", "--version"),
        "git": (cmd("git", "-C", str(ROOT), "rev-parse", "--short", "HEAD") or "?")
        + (" + uncommitted changes" if cmd("git", "-C", str(ROOT), "status", "--porcelain") else ""),
    }


def fmt(x, nd=0):
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    if nd == 0:
        return f"{x:,.0f}"
    return f"{x:,.{nd}f}"


def write_markdown(r: dict, path: Path, argv: list[str], json_path: Path = OUT_JSON) -> None:
    """Rewrite the section in `path` from the results `r`, linking the raw
    results at `json_path` (written by `doc_sections.write_results`)."""
    m = r["machine"]
    ip1, ipv, ipp = r["inproc_single"], r["inproc_vector"], r.get("inproc_pixels")
    s1, sv, sp, fl = r.get("server_single"), r.get("server_vector"), r.get("server_pixels"), r.get("flask_single")
    s0 = r.get("server_single_nopoll")
    enc = r["encoding"]
    n = ipv["num_envs"]
    L = []
    L.append("## Env-server: remote stepping against in-process gymnasium")
    L.append("")
    L.append(
        "Written by `scripts/bench.py` (`make bench`); do not edit by hand. "
        "The machine is shared and noisy: compare the **ratios** (all taken in this one "
        "run, client and server on the same machine, unpinned), not the absolute numbers."
    )
    L.append("")
    L.append("### Machine")
    L.append("")
    L.append(f"- date: {m['date']}, commit `{m['git']}`")
    L.append(f"- CPU: {m['cpu']}, nproc = {m['nproc']}, memory {m['memory']}, Linux {m['kernel']}")
    L.append(
        f"- Python {m['python']}, numpy {m['numpy']}, gymnasium {m['gymnasium']}, orjson {m['orjson']}, "
        f"uvicorn {m['uvicorn']}, flask {m['flask']} / werkzeug {m['werkzeug']}, env-server {m['env-server']}"
    )
    L.append(
        f"- load average (1, 5, 15 min) at the start: {m.get('loadavg_start')}, at the end: "
        f"{m.get('loadavg_end')} (other work on the machine changes the remote numbers a lot: see *floor*)"
    )
    L.append(f"- {m['rustc']}; client: `target/release/examples/bench_client` (reqwest, tokio current-thread runtime)")
    L.append("")
    L.append("Reproduce:")
    L.append("")
    L.append("```sh")
    L.append(
        "make bench    # = .venv/bin/python scripts/bench.py  "
        "(builds the client: cargo build --release -p protocol --example bench_client)"
    )
    if argv:
        L.append(".venv/bin/python scripts/bench.py " + " ".join(shlex.quote(a) for a in argv) + "   # this run")
    L.append("```")
    L.append("")
    L.append("### Results")
    L.append("")
    L.append(
        f"Rows 1-5 ran in {r['inproc_single'].get('rounds', 1)} interleaved rounds (in-process, env-server, "
        "Flask, in-process vector, env-server vector, back to back in each round); each number is the "
        "median over the rounds of that round's own rate or percentile, and the targets use ratios "
        "taken within each round. "
        "Latencies are per step call: `env.step` in-process, a step request's round trip "
        "(client send to observation decoded) remotely. Rates are step calls over the whole "
        "timed loop's wall time, so the resets of ended episodes (one per ~22 random CartPole "
        "steps; not counted as calls) cost time but add no steps. Random valid actions; "
        "a warm-up precedes every timed loop; in-process runs use the same `gymnasium.make` "
        "wrappers as the server's envs."
    )
    L.append("")
    L.append("| # | workload | how | env-steps/s | step calls/s | p50 µs | p99 µs |")
    L.append("|---|---|---|---:|---:|---:|---:|")

    def row(i, name, how, d, steps_key="steps_per_s"):
        if d is None:
            L.append(f"| {i} | {name} | {how} | (failed) | | | |")
            return
        if "error" in d:
            L.append(f"| {i} | {name} | {how} | failed: {d['error'][:80]} | | | |")
            return
        calls = d["requests_per_s"] if steps_key is None else d[steps_key]
        esps = d.get("env_steps_per_s", calls)
        L.append(
            f"| {i} | {name} | {how} | {fmt(esps)} | {fmt(calls)} | {fmt(d['p50_us'], 1)} | {fmt(d['p99_us'], 1)} |"
        )

    row(1, "CartPole-v1, 1 env", f"in-process `gymnasium.make` ({ip1['steps']:,} steps)", ip1)
    row(2, f"CartPole-v1, {n} copies", f"in-process `SyncVectorEnv` ({ipv['requests']:,} steps)", ipv, None)
    row(3, "CartPole-v1, 1 env", f"env-server + Rust client ({(s1 or {}).get('steps', 0):,} steps)", s1)
    if s0:
        row(
            "3'",
            "CartPole-v1, 1 env",
            f"same, server run with `--busy-poll 0` (diagnostic, no target; {s0.get('steps', 0):,} steps)",
            s0,
        )
    row(
        4,
        f"CartPole-v1, {n} copies",
        f"env-server vector instance + Rust client ({(sv or {}).get('requests', 0):,} requests)",
        sv,
        None,
    )
    row(
        5,
        "CartPole-v1, 1 env",
        f"Flask baseline (gym-http-api style) + Rust client ({(fl or {}).get('steps', 0):,} steps)",
        fl,
    )
    env_px = (sp or {}).get("env_id", "CartPole-v1")
    row(
        6,
        f"{env_px} pixels 84x84x3",
        f"env-server + Rust client, uint8 b64 decoded ({(sp or {}).get('steps', 0):,} steps)",
        sp,
    )
    if ipp:
        row("6'", "CartPole-v1 pixels 84x84x3", "in-process step + render + resize (reference)", ipp)
    lf = r.get("loopback_floor")
    if lf:
        L.append(
            f"| floor | 1-byte TCP loopback ping-pong, 2 processes | no HTTP, no env ({lf['requests']:,} round trips) "
            f"| | | {fmt(lf['p50_us'], 1)} | {fmt(lf['p99_us'], 1)} |"
        )
    L.append("")
    L.append("Encoding one 84x84x3 uint8 frame (µs per frame):")
    L.append("")
    L.append("| # | encoding | p50 µs | p99 µs | bytes |")
    L.append("|---|---|---:|---:|---:|")
    if "server_b64" in enc:
        L.append(
            f"| 7 | server's encoder `{enc['server_encoder']}` (to the tensor object) | "
            f"{fmt(enc['server_b64']['p50_us'], 1)} | {fmt(enc['server_b64']['p99_us'], 1)} | |"
        )
        L.append(
            f"| 7 | same + `orjson.dumps` (bytes on the wire) | {fmt(enc['server_b64_dumps']['p50_us'], 1)} | "
            f"{fmt(enc['server_b64_dumps']['p99_us'], 1)} | {enc['server_b64_bytes']:,} |"
        )
    else:
        L.append(f"| 7 | server's encoder | failed: {enc.get('server_encoder_error', '?')[:100]} | | |")
    L.append(
        f"| 7 | plain `base64.b64encode(frame.tobytes())` (floor) | {fmt(enc['plain_b64']['p50_us'], 1)} | "
        f"{fmt(enc['plain_b64']['p99_us'], 1)} | |"
    )
    L.append(
        f"| 7 | nested JSON list: `json.dumps(frame.tolist())` (Flask baseline's way) | "
        f"{fmt(enc['nested_list_json']['p50_us'], 1)} | {fmt(enc['nested_list_json']['p99_us'], 1)} | "
        f"{enc['nested_list_bytes']:,} |"
    )
    L.append(
        f"| 7 | nested JSON list: `orjson.dumps(frame.tolist())` | "
        f"{fmt(enc['nested_list_orjson']['p50_us'], 1)} | {fmt(enc['nested_list_orjson']['p99_us'], 1)} | |"
    )
    L.append("")
    L.append("### Targets")
    L.append("")
    L.append("| target | measured | met? |")
    L.append("|---|---|---|")
    for t in r["targets"]:
        L.append(
            f"| {t['target']} | {t['measured']} | "
            f"{'met' if t['met'] else ('not met' if t['met'] is False else 'n/a')} |"
        )
    L.append("")
    notes = [
        "Servers: env-server is `python -m env_server serve` with its default flags (uvicorn + "
        "httptools + uvloop, one process, busy-poll 250 µs); the baseline is `scripts/bench_flask_server.py`, "
        "gym-http-api style routes on "
        "Flask's own threaded Werkzeug server (HTTP/1.1 keep-alive, a thread per connection), "
        "observations as nested JSON lists, `done` merged. Both clients are the same binary, same "
        "tokio current-thread runtime and reqwest settings (keep-alive, TCP_NODELAY).",
        "The 64-copy remote instance is a `SyncVectorEnv` in the server process (what `vectorization: "
        "auto` picks for CartPole), with next-step autoreset like the in-process one.",
        "The in-process p50 (row 1) is a hot loop. A server's env is stepped by a process woken from "
        "its event loop's wait for every request, with colder caches: the same `env.step` measured "
        "in-process after a 100 µs sleep costs about 3x its hot p50 on this machine, and that is part "
        "of the remote round trip.",
        "Row *floor*: two bare processes bouncing one byte over TCP loopback, unpinned, with no HTTP "
        "and no env: what any client/server round trip on this machine pays before doing anything. "
        "On this VM it is mostly the cross-CPU wake-ups (an idle vCPU halts and is woken by the "
        "host); it is far lower when the two processes share a CPU or when the machine is busy.",
        "Pixels: the server renders the env's own `rgb_array` frame and resizes it to 84x84; most of a "
        "pixel step is that rendering (row 6'), not the wire.",
        *_busy_poll_notes(r),
        *r.get("notes", []),
    ]
    if notes:
        L.append("### Notes")
        L.append("")
        for note in notes:
            L.append(f"- {note}")
        L.append("")
    link = Path(os.path.relpath(json_path, path.parent)).as_posix()
    L.append(f"Raw results (every round, every measurement, the machine): [{link}]({link}).")
    L.append("")
    doc_sections.write_section(path, "env-server-bench", "scripts/bench.py", L, doc_sections.BENCHMARKS_INTRO)


def _busy_poll_notes(r: dict) -> list[str]:
    s1, s0, fl = r.get("server_single") or {}, r.get("server_single_nopoll") or {}, r.get("flask_single") or {}
    cpu = [d.get("server_cpu") for d in (s1, s0, fl)]
    if "p50_us" not in s1 or "p50_us" not in s0 or None in cpu:
        return []
    return [
        "Busy-poll (`serve --busy-poll`, default 250 µs; row 3 vs 3'): after a response, with "
        "nothing else in flight, the server polls its sockets up to 250 µs before its event loop "
        "sleeps, as long as clients send their next request within that window; it stops once one "
        "does not. It spares the wake-up of a halted vCPU on every request of a stepping loop: "
        f"p50 {fmt(s1['p50_us'], 1)} vs {fmt(s0['p50_us'], 1)} µs, {fmt(s1['steps_per_s'])} vs "
        f"{fmt(s0['steps_per_s'])} steps/s. Its cost is CPU while a client steps back to back: "
        f"the server kept {cpu[0]:.2f} CPUs busy during row 3 vs {cpu[1]:.2f} in row 3' "
        f"(Flask: {cpu[2]:.2f}); a client that pauses longer than the window between steps "
        "(a learner's update) gets no spinning at all.",
    ]


def _per_round(r: dict, num: str, den: str, key_num: str, key_den: str | None = None) -> list[float] | None:
    """Ratio num/den taken within each round (both measured back to back)."""
    a, b = r["rounds"].get(num, []), r["rounds"].get(den, [])
    if not a or len(a) != len(b) or any("error" in d for d in a + b):
        return None
    return [x[key_num] / y[key_den or key_num] for x, y in zip(a, b)]


def evaluate(r: dict) -> list[dict]:
    ip1, ipv = r["inproc_single"], r["inproc_vector"]
    s1, sv, fl = r["server_single"], r["server_vector"], r["flask_single"]
    enc = r["encoding"]
    t = []

    def add(target, ratios, fmt_ratio, detail, ok):
        if ratios is None:
            t.append({"target": target, "measured": "failed", "met": None})
            return
        med = float(np.median(ratios))
        rounds = ", ".join(fmt_ratio(x) for x in ratios)
        t.append(
            {
                "target": target,
                "ratio": med,
                "per_round": ratios,
                "met": ok(med),
                "measured": f"**{fmt_ratio(med)}** (median of rounds: {rounds}); {detail}",
            }
        )

    add(
        f"batched remote env-steps/s ≥ {TARGET_VECTOR_FRACTION:.0%} of in-process SyncVectorEnv "
        f"({ipv['num_envs']} copies)",
        _per_round(r, "server_vector", "inproc_vector", "env_steps_per_s"),
        lambda x: f"{x:.0%}",
        f"{fmt(sv.get('env_steps_per_s'))} vs {fmt(ipv.get('env_steps_per_s'))} env-steps/s",
        lambda m: m >= TARGET_VECTOR_FRACTION,
    )
    add(
        f"single-step round trip p50 ≤ {TARGET_SINGLE_P50_X:.0f}x in-process step p50",
        _per_round(r, "server_single", "inproc_single", "p50_us"),
        lambda x: f"{x:.1f}x",
        f"{fmt(s1.get('p50_us'), 1)} µs vs {fmt(ip1.get('p50_us'), 1)} µs",
        lambda m: m <= TARGET_SINGLE_P50_X,
    )
    add(
        f"our single-step steps/s ≥ {TARGET_VS_FLASK_X:.0f}x the Flask baseline's",
        _per_round(r, "server_single", "flask_single", "steps_per_s"),
        lambda x: f"{x:.1f}x",
        f"{fmt(s1.get('steps_per_s'))} vs {fmt(fl.get('steps_per_s'))} steps/s",
        lambda m: m >= TARGET_VS_FLASK_X,
    )
    if "server_b64_dumps" in enc:
        ms = enc["server_b64_dumps"]["p50_us"] / 1000.0
        ms0 = enc["server_b64"]["p50_us"] / 1000.0
        t.append(
            {
                "target": f"base64 encoding of one 84x84x3 uint8 frame < {TARGET_B64_MS} ms (p50)",
                "measured": f"**{ms:.3f} ms** with `orjson.dumps` ({ms0:.3f} ms the encoder alone; "
                f"nested JSON list: {enc['nested_list_json']['p50_us'] / 1000:.3f} ms)",
                "ratio": ms,
                "met": ms < TARGET_B64_MS,
            }
        )
    else:
        t.append(
            {
                "target": f"base64 encoding of one 84x84x3 uint8 frame < {TARGET_B64_MS} ms (p50)",
                "measured": "failed",
                "met": None,
            }
        )
    return t


# --------------------------------------------------------------------------- main


def bench_loopback_floor(n: int) -> dict:
    """Round trip of 1 byte between two processes over TCP loopback (TCP_NODELAY), unpinned:
    the floor under any client/server round trip on this machine (mostly the wake-ups of
    the two processes; on a VM whose idle vCPUs halt, a cross-CPU wake-up is expensive)."""
    import socket

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    pid = os.fork()
    if pid == 0:  # echo child
        try:
            conn = socket.create_connection(("127.0.0.1", port))
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            while True:
                data = conn.recv(64)
                if not data:
                    break
                conn.sendall(data)
        finally:
            os._exit(0)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    clock = time.perf_counter_ns
    warm = max(100, n // 20)
    lat = np.empty(n, dtype=np.int64)
    try:
        for i in range(warm + n):
            s = clock()
            conn.sendall(b"x")
            conn.recv(64)
            if i >= warm:
                lat[i - warm] = clock() - s
    finally:
        conn.close()
        srv.close()
        os.waitpid(pid, 0)
    return {"requests": n, "p50_us": pct(lat, 50), "p99_us": pct(lat, 99)}


RATE_KEYS = (
    "steps_per_s",
    "env_steps_per_s",
    "requests_per_s",
    "p50_us",
    "p90_us",
    "p99_us",
    "mean_us",
    "server_cpu",
    "server_cpu_us",
    "server_cpu_stat_us",
)


def combine(rounds: list[dict]) -> dict:
    """One series of rounds -> medians over the rounds (each round's own p50/p99/rate)."""
    if not rounds:
        return {"error": "not run"}
    for d in rounds:
        if "error" in d:
            return {"error": d["error"]}
    out = dict(rounds[0])
    for k in RATE_KEYS:
        if all(k in d for d in rounds):
            out[k] = float(np.median([d[k] for d in rounds]))
    for k in ("steps", "requests", "resets"):
        if all(k in d for d in rounds):
            out[k] = int(sum(d[k] for d in rounds))
    out["rounds"] = len(rounds)
    out["per_round"] = [
        {k: round(d[k], 1) for k in ("p50_us", "p99_us", "steps_per_s", "env_steps_per_s") if k in d} for d in rounds
    ]
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description="env-server benchmark; writes docs/BENCHMARKS.md")
    ap.add_argument("--single-steps", type=int, default=20_000, help="in total over the rounds")
    ap.add_argument("--flask-steps", type=int, default=20_000, help="in total over the rounds")
    ap.add_argument("--vector-steps", type=int, default=2_000, help="requests, in total over the rounds")
    ap.add_argument("--pixel-steps", type=int, default=500)
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--pixel-env", default="CartPole-v1", choices=["CartPole-v1", "Pendulum-v1"])
    ap.add_argument("--encode-reps", type=int, default=2_000)
    ap.add_argument(
        "--rounds",
        type=int,
        default=4,
        help="interleave in-process and remote runs in this many rounds; ratios are "
        "taken per round and their median reported (default: %(default)s)",
    )
    ap.add_argument("--quick", action="store_true", help="a smoke run with few steps (numbers not meaningful)")
    ap.add_argument("--no-build", action="store_true", help="do not run cargo build (expect the example built)")
    ap.add_argument("--out", type=Path, default=OUT_MD, help="the page to write (default: %(default)s)")
    ap.add_argument(
        "--json", type=Path, default=OUT_JSON, help="the raw results, linked from the page (default: %(default)s)"
    )
    doc_sections.add_from_json(ap)
    ap.add_argument("--log-dir", type=Path, default=ROOT / "target" / "bench-logs")
    ap.add_argument(
        "--server-cmd", default=None, help="command to start env-server (default: this python -m env_server serve)"
    )
    a = ap.parse_args(argv)
    if a.quick:
        a.single_steps = a.flask_steps = 1_000
        a.vector_steps, a.pixel_steps, a.encode_reps, a.rounds = 100, 50, 200, 2
    a.rounds = max(1, a.rounds)
    if a.from_json:
        r = doc_sections.read_results(a.from_json, a.json)
        write_markdown(r, a.out, r.get("argv", []), a.json)
        log(f"wrote {a.out} from {a.from_json}")
        return 0

    t_start = time.monotonic()
    if not a.no_build:
        log("building the Rust client: cargo build --release -p protocol --example bench_client")
        subprocess.run(
            ["cargo", "build", "--release", "-q", "-p", "protocol", "--example", "bench_client"], cwd=ROOT, check=True
        )
    if not CLIENT.exists():
        raise SystemExit(f"{CLIENT} not found: build it with cargo build --release -p protocol --example bench_client")

    # argv: the page names a run's own flags ("# this run").
    r: dict = {"machine": machine_info(), "argv": argv, "notes": [], "rounds": {}}
    py = sys.executable
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("SDL_VIDEODRIVER", "dummy")
    env.setdefault("SDL_AUDIODRIVER", "dummy")
    env["PYTHONUNBUFFERED"] = "1"

    def err(e: Exception) -> dict:
        return {"error": (str(e).splitlines() or [type(e).__name__])[0]}

    # Both servers stay up for the whole run (an idle one costs nothing), so that each
    # round measures in-process, env-server and Flask back to back.
    url = furl = None
    server_argv = shlex.split(a.server_cmd) if a.server_cmd else [*python_server("warning"), "--host", "127.0.0.1"]
    try:
        srv, url = start_server(server_argv, "env-server", a.log_dir, env=env)
        log(f"env-server at {url}")
    except Exception as e:
        srv = None
        r["notes"].append(f"env-server run failed: {type(e).__name__}: {err(e)['error']}")
        log(f"env-server FAILED: {e}")
    # Diagnostic: the same server without busy-poll, to show what the default buys and costs.
    nsrv = nopoll_url = None
    if not a.server_cmd:
        try:
            nsrv, nopoll_url = start_server(server_argv + ["--busy-poll", "0"], "env-server-nopoll", a.log_dir, env=env)
        except Exception as e:
            r["notes"].append(f"env-server --busy-poll 0 run failed: {type(e).__name__}: {err(e)['error']}")
    try:
        fsrv, furl = start_server(
            [
                py,
                str(ROOT / "scripts" / "bench_flask_server.py"),
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--exit-with-parent",
            ],
            "flask-baseline",
            a.log_dir,
            env=env,
        )
        log(f"flask baseline at {furl}")
    except Exception as e:
        fsrv = None
        r["notes"].append(f"flask baseline failed: {type(e).__name__}: {err(e)['error']}")
        log(f"flask FAILED: {e}")

    series = {k: [] for k in ("inproc_single", "server_single", "flask_single", "inproc_vector", "server_vector")}
    if nopoll_url:
        series["server_single_nopoll"] = []

    def remote(key, base_url, args, proc=None):
        if base_url is None:
            series[key].append({"error": "server did not start"})
            return
        try:
            c0, t0 = cpu_seconds(proc.pid) if proc else None, time.monotonic()
            res = run_client([args[0], "--url", base_url, *args[1:]])
            c1 = cpu_seconds(proc.pid) if proc else None
            if c0 is not None and c1 is not None:  # the server's CPUs busy while the client ran
                res["server_cpu"] = (c1 - c0) / (time.monotonic() - t0)
        except Exception as e:
            res = err(e)
            log(f"   FAILED: {e}")
        series[key].append(res)
        log(f"   {key}: {res}")

    try:
        k = a.rounds
        for i in range(k):
            log(f"round {i + 1}/{k}")
            d = bench_inprocess_single(a.single_steps // k, warmup=max(200, a.single_steps // k // 20))
            series["inproc_single"].append(d)
            log(f"   inproc_single: {d}")
            remote("server_single", url, ["single", "--steps", str(a.single_steps // k)], srv)
            if nopoll_url:
                remote("server_single_nopoll", nopoll_url, ["single", "--steps", str(a.single_steps // k)], nsrv)
            remote("flask_single", furl, ["flask", "--steps", str(a.flask_steps // k)], fsrv)
            d = bench_inprocess_vector(a.num_envs, a.vector_steps // k, warmup=max(20, a.vector_steps // k // 20))
            series["inproc_vector"].append(d)
            log(f"   inproc_vector: {d}")
            remote("server_vector", url, ["vector", "--num-envs", str(a.num_envs), "--steps", str(a.vector_steps // k)])
        log("pixels")
        r["inproc_pixels"] = bench_inprocess_pixels(a.pixel_steps, warmup=max(10, a.pixel_steps // 10))
        log(f"   inproc_pixels: {r['inproc_pixels']}")
        series["server_pixels"] = []
        remote("server_pixels", url, ["pixels", "--env", a.pixel_env, "--steps", str(a.pixel_steps)])
    finally:
        for p in (srv, nsrv, fsrv):
            if p is not None:
                stop(p)
    log("encoding one 84x84x3 frame")
    r["encoding"] = bench_encoding(a.encode_reps)
    log(f"   {json.dumps(r['encoding'])}")
    log("loopback floor")
    r["loopback_floor"] = bench_loopback_floor(a.single_steps // 2)
    log(f"   {r['loopback_floor']}")

    r["rounds"] = series
    for key, rounds in series.items():
        r[key] = combine(rounds)
    r["machine"]["loadavg_end"] = machine.loadavg()
    r["targets"] = evaluate(r)
    r["elapsed_s"] = round(time.monotonic() - t_start, 1)
    if a.quick:
        r["notes"].append("--quick run: too few steps for meaningful numbers.")
    doc_sections.write_results(r, a.json)
    write_markdown(r, a.out, argv, a.json)
    print(json.dumps(r, indent=1))
    log(f"wrote {a.out} and {a.json} in {r['elapsed_s']} s")
    for t in r["targets"]:
        word = {True: "MET    ", False: "NOT MET", None: "FAILED "}[t["met"]]
        log(f"{word} {t['target']}: {t['measured']}")
    # A target not met is a result; a measurement that could not be taken is a failure.
    return 1 if any(t["met"] is None for t in r["targets"]) else 0


if __name__ == "__main__":
    sys.exit(main())
