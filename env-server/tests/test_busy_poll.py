"""`serve --busy-poll`: spinning after a response must not change answers, stall other
clients, or burn CPU while a client pauses between requests."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest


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
    r = subprocess.run(
        [sys.executable, "-m", "env_server", "serve", "--port", "0", "--busy-poll", value],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "--busy-poll" in r.stderr


def test_spinning_and_plain_servers_answer_alike(start_server):
    spinning, plain = start_server("--busy-poll", "100000"), start_server("--busy-poll", "0")
    a, b = spinning.client(), plain.client()
    try:
        assert _episode(a) == _episode(b)
    finally:
        a.close()
        b.close()


def _probed(start_server, tmp_path, *args: str, window_s: float | None = None):
    """A server whose spins are recorded (plugins/busy_poll_probe.py); returns it and
    a function listing its spins so far, "ready" or "window" each."""
    log = tmp_path / "spins.log"
    env = {"ENV_SERVER_PLUGINS": "plugin_envs,busy_poll_probe", "BUSY_POLL_PROBE_LOG": str(log)}
    if window_s is not None:
        env["BUSY_POLL_PROBE_WINDOW_S"] = str(window_s)
    server = start_server(*args, env=env)
    return server, lambda: log.read_text().split() if log.exists() else []


def test_spin_does_not_hold_up_other_connections(start_server, tmp_path):
    # Spinning on, its window widened by the probe to 60 s: a spin that waited for the
    # stepper's connection alone would hold the other requests up for a minute and end
    # by its window, not by a ready socket.
    server, spins = _probed(start_server, tmp_path, "--busy-poll", "100000", window_s=60)
    stepper, other = server.client(), server.client()
    iid = stepper.create()
    stepper.reset(iid)
    other.get("/v1/health")
    try:
        for _ in range(5):
            stepper.step(iid, 0)  # the server now spins, waiting for this connection
            assert other.get("/v1/health").status == 200  # another open connection
            fresh = server.client()  # and a new one, through the listening socket
            assert fresh.get("/v1/health").status == 200
            fresh.close()
            assert "window" not in spins()
    finally:
        stepper.close()
        other.close()
    # Each round spun after the step (ended by the other request), after the other
    # response (ended by the new connection) and after the new one's (ended by its close).
    assert spins().count("ready") >= 5 * 3, spins()


def test_a_pausing_client_costs_no_spinning(start_server, tmp_path):
    # A 1 ms window and 100 ms pauses: a request that comes after its window ends the
    # spinning until requests come inside it again.
    server, spins = _probed(start_server, tmp_path, "--busy-poll", "1000")
    c = server.client()
    iid = c.create()
    c.reset(iid)
    try:
        time.sleep(0.1)
        c.step(iid, 0)  # served only once the spin after reset's response has ended
        before = spins()
        assert before, "no spin recorded, not even after the first response"
        for t in range(10):
            time.sleep(0.1)  # far longer than the window: the server should not spin
            r = c.step(iid, t % 2)
            if r["terminated"] or r["truncated"]:
                c.reset(iid)
        # Spinning after every response would add a spin per step.
        assert spins() == before
    finally:
        c.close()
