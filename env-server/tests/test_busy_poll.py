"""`serve --busy-poll`: spinning after a response must not change answers, stall other
clients, or burn CPU while a client pauses between requests."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _episode(client, steps: int = 40) -> list:
    iid = client.create(seed=3)
    out = [client.reset(iid)["observation"]]
    for t in range(steps):
        r = client.step(iid, t % 2)
        out.append((r["observation"], r["reward"], r["terminated"], r["truncated"]))
        if r["terminated"] or r["truncated"]:
            out.append(client.reset(iid)["observation"])
    return out


@pytest.mark.parametrize("value", ["-1", "nan", "100001", "x"])
def test_bad_window_is_refused(value):
    r = subprocess.run([sys.executable, "-m", "env_server", "serve", "--port", "0",
                        "--busy-poll", value], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--busy-poll" in r.stderr


def test_spinning_and_plain_servers_answer_alike(start_server):
    spinning, plain = start_server("--busy-poll", "100000"), start_server("--busy-poll", "0")
    a, b = spinning.client(), plain.client()
    try:
        assert _episode(a) == _episode(b)
    finally:
        a.close()
        b.close()


def test_spin_does_not_hold_up_other_connections(start_server):
    server = start_server("--busy-poll", "100000")  # 0.1 s: a stall would show
    stepper, other = server.client(), server.client()
    iid = stepper.create()
    stepper.reset(iid)
    other.get("/v1/health")
    try:
        for _ in range(5):
            stepper.step(iid, 0)  # the server now spins, waiting for this connection
            t0 = time.monotonic()
            assert other.get("/v1/health").status == 200  # another open connection
            fresh = server.client()  # and a new one, through the listening socket
            assert fresh.get("/v1/health").status == 200
            fresh.close()
            assert time.monotonic() - t0 < 0.05
    finally:
        stepper.close()
        other.close()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_pausing_client_costs_no_spinning(start_server):
    server = start_server("--busy-poll", "20000")  # 20 ms window
    c = server.client()
    iid = c.create()
    c.reset(iid)
    try:
        before, t0 = _cpu_seconds(server.proc.pid), time.monotonic()
        for t in range(25):
            time.sleep(0.04)  # longer than the window: the server should stop spinning
            r = c.step(iid, t % 2)
            if r["terminated"] or r["truncated"]:
                c.reset(iid)
        busy = (_cpu_seconds(server.proc.pid) - before) / (time.monotonic() - t0)
    finally:
        c.close()
    # Spinning the whole window after every step would keep a CPU about half busy.
    assert busy < 0.15, busy
