#!/usr/bin/env python3
"""Soak the env-server: many good clients stepping their own instances while a stream of
bad requests goes on, for a while; report what it did to the good clients and the server.

    .venv/bin/python scripts/soak.py --clients 200 --seconds 600 --json docs/results/soak.json

It starts its own server (`python -m env_server serve`, with room for the clients'
instances) and reports: 5xx answers (any client), errors of the good clients, the
server's RSS (with its worker processes) after warm-up and at the end, and the good
clients' step latency (p50, p99, max).
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from procs import python_server, rss_kib

ROOT = Path(__file__).resolve().parents[1]
HEADERS = {"Content-Type": "application/json"}


class Tally:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.server_errors: dict[str, int] = {}  # "status code" -> count, any client
        self.good_errors: list[str] = []
        self.bad_answers: dict[str, int] = {}  # what the bad requests got
        self.latencies: list[list[float]] = []
        self.steps = 0

    def answer(self, status: int, body: bytes, bad: bool) -> None:
        """Count an answer: every 5xx (0: none at all), and everything a bad request got."""
        key = f"{status} {_code(body) if status >= 400 else 'ok'}"
        with self.lock:
            if status >= 500 or status == 0:
                self.server_errors[key] = self.server_errors.get(key, 0) + 1
            if bad:
                self.bad_answers[key] = self.bad_answers.get(key, 0) + 1


def _code(body: bytes) -> str:
    try:
        return json.loads(body).get("code", "?")
    except (ValueError, AttributeError):
        return body[:40].decode("latin-1")


def good_client(port: int, index: int, stop: threading.Event, warm: threading.Barrier, tally: Tally) -> None:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    latencies: list[float] = []
    with tally.lock:
        tally.latencies.append(latencies)

    def call(method: str, path: str, body=None):
        conn.request(method, path, None if body is None else json.dumps(body), HEADERS)
        r = conn.getresponse()
        data = r.read()
        if r.status >= 400:
            tally.answer(r.status, data, bad=False)
            raise RuntimeError(f"{method} {path}: {r.status} {data[:200]!r}")
        return json.loads(data) if data else None

    try:
        iid = call("POST", "/v1/instances", {"env_id": "CartPole-v1", "seed": index})["instance_id"]
        call("POST", f"/v1/instances/{iid}/reset", {})
        warm.wait()
        t = 0
        while not stop.is_set():
            start = time.perf_counter()
            r = call("POST", f"/v1/instances/{iid}/step", {"action": t % 2})
            latencies.append(time.perf_counter() - start)
            t += 1
            if r["terminated"] or r["truncated"]:
                call("POST", f"/v1/instances/{iid}/reset", {})
        call("DELETE", f"/v1/instances/{iid}")
    except Exception as e:  # counted: a good client must see none
        with tally.lock:
            tally.good_errors.append(f"client {index}: {type(e).__name__}: {e}")
        try:
            warm.abort()
        except threading.BrokenBarrierError:
            pass
    finally:
        conn.close()


def _raw(port: int, data: bytes) -> tuple[int, bytes]:
    """Send raw bytes, read the answer until the server closes."""
    with socket.create_connection(("127.0.0.1", port), timeout=60) as sock:
        sock.sendall(data)
        answer = b""
        try:
            while chunk := sock.recv(65536):
                answer += chunk
        except ConnectionResetError:
            pass
    head, _, body = answer.partition(b"\r\n\r\n")
    try:
        return int(head.split(b" ", 2)[1]), body
    except (IndexError, ValueError):
        return 0, answer


def bad_requests(port: int, stop: threading.Event, tally: Tally) -> None:
    """A stream of requests that must each be refused with a 4xx and change nothing."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)

    def send(method, path, body: bytes | None, headers=HEADERS):
        conn.request(method, path, body, headers)
        r = conn.getresponse()
        data = r.read()
        tally.answer(r.status, data, bad=True)
        return r.status, data

    ids = []
    for env_id in (b"RobotGridWorld-v0", b"CartPole-v1"):
        _, data = send("POST", "/v1/instances", b'{"env_id": "%s"}' % env_id)
        ids.append(json.loads(data)["instance_id"])
        send("POST", f"/v1/instances/{ids[-1]}/reset", b"{}")
    grid, cartpole = ids
    huge = {
        "env_id": "CartPole-v1",
        "num_envs": 16,
        "vectorization": "sync",
        "observation": {"mode": "pixels", "width": 1024, "height": 1024, "frame_stack": 16},
    }
    cases = [
        lambda: send("POST", "/v1/instances", b'{"env_id": '),
        lambda: send("POST", "/v1/instances", b'{"env_id": "CartPole-v1"}', {"Content-Type": "text/plain"}),
        lambda: send("GET", "/v1/info", None, {"Host": "evil.example"}),
        lambda: send("POST", "/v1/instances", json.dumps(huge).encode()),
        lambda: send("POST", "/v1/instances", b'{"env_id": "CartPole-v1", "num_envs": 256, "vectorization": "async"}'),
        lambda: send("POST", "/v1/instances", b'{"env_id": "os.system"}'),
        lambda: send("POST", "/v1/instances/nope/step", b'{"action": 0}'),
        lambda: send("POST", f"/v1/instances/{grid}/step", b'{"action": 7}'),
        lambda: send("POST", f"/v1/instances/{cartpole}/reset", b'{"options": {"low": "abc"}}'),
        lambda: send("POST", f"/v1/instances/{cartpole}/step", b'{"action": [0, 1]}'),
        lambda: send("GET", f"/v1/instances/{grid}/q_star?gamma=0.9999999999", None),
        lambda: send("DELETE", "/v1/instances", None),
        lambda: send("POST", "/v1/instances", b'{"env_id": "CartPole-v1", "kwargs": {"x": 1}}'),
        lambda: tally.answer(*_raw(port, b"GET /v1/health HTTP/1.1\r\nHost: \x00\r\n\r\n"), bad=True),
        lambda: tally.answer(
            *_raw(
                port,
                b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Length: 5\r\nTransfer-Encoding: chunked\r\n\r\n",
            ),
            bad=True,
        ),
    ]
    rng = random.Random(0)
    while not stop.is_set():
        try:
            rng.choice(cases)()
        except (OSError, http.client.HTTPException):
            conn.close()  # reconnects on the next request
        # After a refused reset an instance needs a good one (an episode may end too).
        if rng.random() < 0.1:
            send("POST", f"/v1/instances/{rng.choice(ids)}/reset", b"{}")


def stalled_connections(port: int, stop: threading.Event) -> None:
    """Connections that send half a request head and stall: the server must close them."""
    while not stop.is_set():
        socks = []
        for _ in range(20):
            s = socket.create_connection(("127.0.0.1", port))
            s.sendall(b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            socks.append(s)
        stop.wait(15)  # past the server's header timeout (10 s)
        for s in socks:
            s.close()


def percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=200, help="good clients, one instance each")
    ap.add_argument("--seconds", type=float, default=600.0, help="how long the good clients step")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--server-arg", action="append", default=[], help="another flag for the server (repeatable)")
    a = ap.parse_args()

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(ROOT / d) for d in ("env-server", "env-server/client")))
    cmd = [*python_server("error"), "--max-instances", str(a.clients + 16), *a.server_arg]
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    line = server.stdout.readline().strip()
    port = int(line.rsplit(":", 1)[1])
    tally, stop = Tally(), threading.Event()
    warm = threading.Barrier(a.clients + 1)
    threads = [threading.Thread(target=good_client, args=(port, i, stop, warm, tally)) for i in range(a.clients)]
    for t in threads:
        t.start()
    warm.wait()  # every good client has its instance
    others = [
        threading.Thread(target=bad_requests, args=(port, stop, tally)),
        threading.Thread(target=stalled_connections, args=(port, stop)),
    ]
    for t in others:
        t.start()
    time.sleep(min(30.0, a.seconds / 10))  # warm-up: caches, allocator arenas
    rss_start = rss_kib(server.pid)
    steps_start = sum(len(x) for x in tally.latencies)
    t_start = time.monotonic()
    rss_samples = [rss_start]
    while time.monotonic() - t_start < a.seconds:
        time.sleep(min(10.0, a.seconds / 20))
        rss_samples.append(rss_kib(server.pid))
    rss_end = rss_kib(server.pid)
    steps = sum(len(x) for x in tally.latencies) - steps_start
    elapsed = time.monotonic() - t_start
    stop.set()
    for t in threads + others:
        t.join(120)
    server.terminate()
    server.wait(60)
    latencies = [x for per in tally.latencies for x in per]
    result = {
        "command": " ".join(["scripts/soak.py", *sys.argv[1:]]),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "kernel": platform.release()},
        "clients": a.clients,
        "seconds": round(elapsed, 1),
        "steps": steps,
        "steps_per_s": round(steps / elapsed, 1),
        "server_errors_5xx": tally.server_errors,
        "good_client_errors": tally.good_errors[:20],
        "good_client_error_count": len(tally.good_errors),
        "bad_request_answers": dict(sorted(tally.bad_answers.items())),
        "rss_kib": {
            "start": rss_start,
            "end": rss_end,
            "max": max(rss_samples),
            "change": round(rss_end / rss_start - 1, 4),
        },
        "step_latency_ms": {
            "p50": round(percentile(latencies, 0.5) * 1e3, 2),
            "p99": round(percentile(latencies, 0.99) * 1e3, 2),
            "max": round(max(latencies) * 1e3, 2),
        },
    }
    print(json.dumps(result, indent=2))
    if a.json:
        a.json.write_text(json.dumps(result, indent=2) + "\n")
    ok = not tally.server_errors and not tally.good_errors and abs(result["rss_kib"]["change"]) <= 0.05
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
