#!/usr/bin/env python3
"""The reproductions of issue 16 against a server tree: how long /v1/health waits while
another client's heavy request runs, and what a stalled or flooding client does.

    .venv/bin/python scripts/stalls.py [--tree DIR] [--json OUT]

--tree is the repository whose env-server runs (default: this one), so the same
command measures another branch. Each case prints one line; nothing here is a test.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import socket
import subprocess
import threading
import time
from pathlib import Path

from procs import python_server  # scripts/procs.py

ROOT = Path(__file__).resolve().parents[1]
# The serpentine 9 x 20 grid: walls every other column, a gap at alternate ends.
SERPENTINE = {
    "rows": 9,
    "cols": 20,
    "start": [0, 0],
    "goal": [8, 19],
    "slip": 0.75,
    "walls": [[r, c] for c in range(1, 20, 2) for r in range(9) if r != (8 if c % 4 == 1 else 0)][:49],
}


def start(tree: Path, *args: str, prefix: tuple[str, ...] = ()) -> tuple[subprocess.Popen, int]:
    # The tree's server and its client distribution (the codecs and problem codes).
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(tree / d) for d in ("env-server", "env-server/client")))
    proc = subprocess.Popen(
        [*prefix, *python_server("error"), *args],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    return proc, int(proc.stdout.readline().strip().rsplit(":", 1)[1])


def call(port: int, method: str, path: str, body=None, timeout: float = 300):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    conn.request(method, path, None if body is None else json.dumps(body), {"Content-Type": "application/json"})
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, data


def health_while(port: int, heavy) -> dict:
    """The longest /v1/health wait while heavy() runs on another connection."""
    done, out = threading.Event(), {}

    def run():
        t = time.perf_counter()
        out["status"] = heavy()
        out["heavy_s"] = time.perf_counter() - t
        done.set()

    threading.Thread(target=run, daemon=True).start()
    worst, probes = 0.0, 0
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=300)
    while not done.is_set():
        t = time.perf_counter()
        conn.request("GET", "/v1/health")
        conn.getresponse().read()
        worst, probes = max(worst, time.perf_counter() - t), probes + 1
    conn.close()
    return {
        "status": out["status"],
        "heavy_s": round(out["heavy_s"], 3),
        "health_max_ms": round(worst * 1e3, 1),
        "probes": probes,
    }


def pixel_steps(port: int) -> dict:
    # 12 copies of 1024 x 1024 RGB: 36 MiB of observation a step, inside the default budget.
    status, data = call(
        port,
        "POST",
        "/v1/instances",
        {
            "env_id": "CartPole-v1",
            "num_envs": 12,
            "vectorization": "sync",
            "observation": {"mode": "pixels", "width": 1024, "height": 1024},
        },
    )
    iid = json.loads(data)["instance_id"]
    call(port, "POST", f"/v1/instances/{iid}/reset", {})

    def steps():
        for _ in range(3):
            status, _ = call(port, "POST", f"/v1/instances/{iid}/step", {"action": [0] * 12})
        return status

    result = health_while(port, steps)
    call(port, "DELETE", f"/v1/instances/{iid}")
    return result


def q_star(port: int, gamma: float) -> dict:
    _, data = call(port, "POST", "/v1/instances", {"env_id": "RobotGridWorld-v0", "kwargs": SERPENTINE})
    iid = json.loads(data)["instance_id"]
    result = health_while(port, lambda: call(port, "GET", f"/v1/instances/{iid}/q_star?gamma={gamma}")[0])
    call(port, "DELETE", f"/v1/instances/{iid}")
    return result


def huge_create(port: int) -> dict:
    t = time.perf_counter()
    status, data = call(
        port,
        "POST",
        "/v1/instances",
        {
            "env_id": "CartPole-v1",
            "num_envs": 16,
            "vectorization": "sync",
            "observation": {"mode": "pixels", "width": 1024, "height": 1024, "frame_stack": 16},
        },
    )
    return {
        "status": status,
        "answer_s": round(time.perf_counter() - t, 3),
        "code": json.loads(data).get("code") if status >= 400 else None,
    }


def stalled(port: int, wait_s: float) -> dict:
    """Half a request head, then nothing: is the connection closed within wait_s?"""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.sendall(b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    sock.settimeout(wait_s)
    t = time.perf_counter()
    try:
        answer = sock.recv(4096)
        closed = True
    except TimeoutError:
        answer, closed = b"", False
    sock.close()
    return {
        "closed": closed,
        "after_s": round(time.perf_counter() - t, 2),
        "answer": answer.split(b"\r\n", 1)[0].decode(),
    }


def flood(tree: Path) -> dict:
    """1,088 idle connections to a server with 1,024 descriptors, then one more client."""
    proc, port = start(tree, prefix=("prlimit", "--nofile=1024:1024", "--"))
    socks = []
    for _ in range(1088):
        try:
            socks.append(socket.create_connection(("127.0.0.1", port), timeout=5))
        except OSError:
            break
    try:
        status, data = call(port, "GET", "/v1/health", timeout=10)
        answer = f"{status} {json.loads(data).get('code', 'ok')}"
    except (OSError, http.client.HTTPException) as e:
        answer = type(e).__name__
    for s in socks:
        s.close()
    time.sleep(1)
    try:
        after = call(port, "GET", "/v1/health", timeout=10)[0]
    except (OSError, http.client.HTTPException) as e:
        after = type(e).__name__
    proc.terminate()
    proc.wait(30)
    return {"connections": len(socks), "new_client": answer, "after_flood": after}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", type=Path, default=ROOT)
    ap.add_argument("--json", type=Path)
    ap.add_argument(
        "--no-huge", action="store_true", help="skip the huge create (on a tree without a budget it takes > 5 GiB)"
    )
    a = ap.parse_args()
    proc, port = start(a.tree)
    results = {}
    try:
        cases = [] if a.no_huge else [("huge_create", lambda: huge_create(port))]
        for name, case in [
            *cases,
            ("pixel_steps_12x1024", lambda: pixel_steps(port)),
            ("q_star_gamma_0.9999999999", lambda: q_star(port, 0.9999999999)),
            ("q_star_gamma_0.999", lambda: q_star(port, 0.999)),
            ("stalled_head_15s", lambda: stalled(port, 15.0)),
        ]:
            results[name] = case()
            print(name, results[name], flush=True)
    finally:
        proc.terminate()
        proc.wait(30)
    results["flood_1088_at_nofile_1024"] = flood(a.tree)
    print("flood_1088_at_nofile_1024", results["flood_1088_at_nofile_1024"], flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
