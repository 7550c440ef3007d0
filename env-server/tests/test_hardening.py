"""The server under attack: its budget, its clock, and a client that stalls or floods it.

Each test runs its own server process with the limits it needs; no test waits for a
deadline to pass by the clock: each checks the order in which things happen.
"""

import json
import os
import select
import signal
import socket
import threading
import time

import pytest
from conftest import PYTHON_SERVER, alive, descendants
from env_server import budget
from procs import rss_kib

CARTPOLE_PIXELS = {"mode": "pixels", "width": 64, "height": 64}
# A request whose body stops short of its Content-Length.
SHORT_BODY = (
    b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n"
    b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n"
    b'{"env_id": '
)


def _workers(pid: int) -> set[int]:
    """The async vector workers: the server's grandchildren (children of its forkserver)."""
    children = set()
    for p in descendants(pid):
        try:
            with open(f"/proc/{p}/stat") as f:
                if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                    children.add(p)
        except OSError:
            pass
    return descendants(pid) - children


def _gone(pids: set[int]) -> None:
    for _ in range(1000):  # bounds the wait only
        if not any(alive(pid) for pid in pids):
            return
        time.sleep(0.01)
    pytest.fail(f"processes {pids} still alive")


def _problem(r, code: str, status: int) -> dict:
    assert r.status == status and r.headers["content-type"] == "application/problem+json", r
    assert r.json["code"] == code, r
    return r.json


def _raw_answer(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    sock.settimeout(60)  # only bounds a server that never answers
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data


def _problem_of(raw: bytes, status: int, code: str) -> dict:
    head, _, body = raw.partition(b"\r\n\r\n")
    assert head.startswith(f"HTTP/1.1 {status} ".encode()), raw
    assert b"content-type: application/problem+json" in head.lower(), raw
    problem = json.loads(body)
    assert problem["code"] == code, problem
    return problem


def test_a_create_over_the_budget_is_refused_before_it_is_built(start_server):
    server = start_server("--max-worker-processes", "3", "--max-observation-bytes", str(4 * 64 * 64 * 3))
    c = server.client()
    before = rss_kib(server.proc.pid)
    # The reproductions, each inside every per-field limit.
    huge = {
        "env_id": "CartPole-v1",
        "num_envs": 16,
        "vectorization": "sync",
        "observation": {"mode": "pixels", "width": 1024, "height": 1024, "frame_stack": 16},
    }
    many = {"env_id": "CartPole-v1", "num_envs": 256, "vectorization": "async"}
    for _ in range(20):
        budget = _problem(c.post("/v1/instances", huge), "over_budget", 413)["budget"]
        assert budget["observation_bytes"]["requested"] == 16 * 1024 * 1024 * 3 * 16
        assert budget["observation_bytes"]["used"] == 0
        budget = _problem(c.post("/v1/instances", many), "over_budget", 413)["budget"]
        assert budget["worker_processes"] == {"cap": 3, "used": 0, "requested": 256}
    # Neither was built: no worker started, and memory stayed where it was.
    assert not _workers(server.proc.pid)
    assert rss_kib(server.proc.pid) < before + 100 * 1024

    # What fits is made; what fits only once others are gone is budget_full, until they are.
    first = c.create("CartPole-v1", num_envs=2, vectorization="sync", observation=CARTPOLE_PIXELS)
    info = c.ok("GET", "/v1/info")["budget"]
    assert info["observation_bytes"] == {"cap": 4 * 64 * 64 * 3, "used": 2 * 64 * 64 * 3}
    pixels3 = {"env_id": "CartPole-v1", "num_envs": 3, "vectorization": "sync", "observation": CARTPOLE_PIXELS}
    budget = _problem(c.post("/v1/instances", pixels3), "budget_full", 429)["budget"]
    assert budget["observation_bytes"]["requested"] == 3 * 64 * 64 * 3
    async2 = c.create("CartPole-v1", num_envs=2, vectorization="async")
    async2_more = {"env_id": "CartPole-v1", "num_envs": 2, "vectorization": "async"}
    assert _problem(c.post("/v1/instances", async2_more), "budget_full", 429)["budget"]["worker_processes"] == {
        "cap": 3,
        "used": 2,
        "requested": 2,
    }
    c.reset(first)
    c.step(first, [0, 1])  # the instances in the budget work as ever
    assert c.request("DELETE", f"/v1/instances/{first}").status == 204
    assert c.request("DELETE", f"/v1/instances/{async2}").status == 204
    c.created.clear()
    assert c.ok("GET", "/v1/info")["budget"]["worker_processes"]["used"] == 0
    c.create(**pixels3)
    c.create(**async2_more)
    c.close()


def test_responses_over_the_cap_are_refused_and_lose_nothing(start_server):
    cap = budget.FRAMING_BYTES + 20000
    server = start_server("--max-response-bytes", str(cap))
    c = server.client()
    # A 64 x 64 RGB frame is 12,288 bytes, 16,384 encoded: one copy fits, two do not.
    c.create("CartPole-v1", num_envs=1, observation=CARTPOLE_PIXELS)
    big = {"env_id": "CartPole-v1", "num_envs": 2, "observation": CARTPOLE_PIXELS}
    assert _problem(c.post("/v1/instances", big), "over_budget", 413)["budget"]["response_bytes"] == {
        "cap": cap,
        "requested": 2 * 64 * 64 * 4 + budget.FRAMING_BYTES,
    }
    iid = c.create("CartPole-v1", seed=0)
    c.reset(iid)
    # CartPole renders 600 x 400 frames: over the cap, and the instance goes on.
    r = c.get(f"/v1/instances/{iid}/render")
    assert _problem(r, "response_too_large", 413)["limit"] == cap
    c.step(iid, 0)
    c.close()


def test_stalled_requests_are_answered_408_and_closed(start_server):
    server = start_server("--header-timeout", "1", "--body-timeout", "1")
    silent = socket.create_connection(("127.0.0.1", server.port))
    head_only = socket.create_connection(("127.0.0.1", server.port))
    head_only.sendall(b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    short_body = socket.create_connection(("127.0.0.1", server.port))
    short_body.sendall(SHORT_BODY)
    # While those stall, another client is served in full.
    c = server.client()
    iid = c.create("CartPole-v1")
    c.reset(iid)
    c.step(iid, 0)
    for sock, what in ((silent, "head"), (head_only, "head"), (short_body, "body")):
        problem = _problem_of(_raw_answer(sock), 408, "request_timeout")
        assert what in problem["detail"]
        sock.close()
    # The stalled create made nothing; the served client's connection is still open.
    assert [i["instance_id"] for i in c.ok("GET", "/v1/instances")["instances"]] == [iid]
    c.close()


def _half_head(port: int) -> socket.socket:
    """A connection that stalls in its request head: its 408 says a header timeout has passed."""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.sendall(b"GET /v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    return sock


def _readable(sock: socket.socket) -> bool:
    return bool(select.select([sock], [], [], 0)[0])


# The read deadlines share one timer per connection, which requests move lazily
# (http_protocol.py): the tests below pin what that must not change.


def test_a_kept_alive_connection_is_served_across_deadlines_and_still_times_out(start_server):
    server = start_server("--header-timeout", "1", "--body-timeout", "1")
    c = server.client()
    for _ in range(2):  # two header timeouts: the connection's timer fires among its requests
        clock = _half_head(server.port)
        while not _readable(clock):
            assert c.ok("GET", "/v1/health") == {"status": "ok"}
        _problem_of(_raw_answer(clock), 408, "request_timeout")
        clock.close()
    # The same connection, now slow in a head of its own.
    c.conn.sock.sendall(b"GET /v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    assert "head" in _problem_of(_raw_answer(c.conn.sock), 408, "request_timeout")["detail"]
    c.conn.close()


def test_a_body_deadline_sooner_than_the_head_deadline_is_kept(start_server):
    server = start_server("--header-timeout", "600", "--body-timeout", "1")
    c = server.client()
    assert c.ok("GET", "/v1/health") == {"status": "ok"}
    c.conn.sock.sendall(SHORT_BODY)
    # Answered after 1 s, not 600: _raw_answer gives up after 60.
    assert "body" in _problem_of(_raw_answer(c.conn.sock), 408, "request_timeout")["detail"]
    c.conn.close()


def test_a_body_deadline_later_than_the_head_deadline_is_kept(start_server):
    server = start_server("--header-timeout", "1", "--body-timeout", "5")
    short_body = socket.create_connection(("127.0.0.1", server.port))
    short_body.sendall(SHORT_BODY)  # its timer is set for the head's deadline
    clock = _half_head(server.port)  # accepted after short_body: times out after it
    select.select([clock], [], [], 60)
    assert _readable(clock) and not _readable(short_body)  # the timer fired, and slept on
    _problem_of(_raw_answer(clock), 408, "request_timeout")
    assert "body" in _problem_of(_raw_answer(short_body), 408, "request_timeout")["detail"]
    for sock in (clock, short_body):
        sock.close()


def test_an_answer_slower_than_the_read_deadlines_is_not_cut(start_server, tmp_path):
    gate = tmp_path / "gate"
    server = start_server(
        "--allow",
        "test/Slow-v0",
        "--header-timeout",
        "1",
        "--body-timeout",
        "1",
        env={"ENV_SERVER_TEST_GATE": str(gate)},
    )
    c = server.client()
    iid = c.create("test/Slow-v0")
    c.reset(iid)
    answers = []
    stepping = threading.Thread(target=lambda: answers.append(c.post(f"/v1/instances/{iid}/step", {"action": 0})))
    stepping.start()
    deadline = time.monotonic() + 60  # only bounds the wait
    while not (tmp_path / "gate.entered").exists():
        assert time.monotonic() < deadline, "the slow step never began"
        time.sleep(0.01)
    clock = _half_head(server.port)  # opened after the step's body was read
    _problem_of(_raw_answer(clock), 408, "request_timeout")
    clock.close()
    gate.touch()
    stepping.join(60)
    assert answers[0].status == 200, answers
    c.step(iid, 0)  # and the connection stays open
    c.close()


def test_an_endless_request_head_is_refused(start_server):
    server = start_server()
    sock = socket.create_connection(("127.0.0.1", server.port))
    # 100 x 1 KiB headers: over the 64 KiB cap on a request head.
    sock.sendall(
        b"GET /v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        + b"".join(b"X-Pad-%d: %s\r\n" % (i, b"a" * 1024) for i in range(100))
    )
    assert "65536 bytes" in _problem_of(_raw_answer(sock), 400, "invalid_request")["detail"]
    sock.close()


def test_a_hung_worker_times_out_and_its_instance_can_be_deleted(start_server):
    # The deadline also covers the create, whose first async build starts the forkserver and
    # imports gymnasium in it: 1 s was missed at a load average of 7.
    server = start_server("--call-timeout", "5")
    c = server.client()
    iid = c.create("CartPole-v1", num_envs=1, vectorization="async", seed=0)
    c.reset(iid)
    workers = _workers(server.proc.pid)
    assert len(workers) == 1
    for pid in workers:
        os.kill(pid, signal.SIGSTOP)
    problem = _problem(c.post(f"/v1/instances/{iid}/step", {"action": [0]}), "env_timeout", 504)
    assert problem["instance_id"] == iid and problem["timeout_s"] == 5.0
    _gone(workers)  # killed: the thread waiting on its pipe is free
    assert c.ok("GET", f"/v1/instances/{iid}")["status"] == "broken"
    _problem(c.post(f"/v1/instances/{iid}/step", {"action": [0]}), "instance_broken", 409)
    assert c.request("DELETE", f"/v1/instances/{iid}").status == 204
    c.created.clear()
    assert c.ok("GET", "/v1/info")["budget"]["worker_processes"]["used"] == 0
    # The server goes on: a new async instance steps.
    again = c.create("CartPole-v1", num_envs=1, vectorization="async", seed=0)
    c.reset(again)
    c.step(again, [0])
    c.close()


def test_shutdown_completes_while_a_worker_hangs_mid_step(start_server):
    server = start_server("--shutdown-timeout", "1")  # the call timeout stays 60 s
    c = server.client()
    iid = c.create("CartPole-v1", num_envs=1, vectorization="async", seed=0)
    c.reset(iid)
    workers = _workers(server.proc.pid)
    for pid in workers:
        os.kill(pid, signal.SIGSTOP)
    stepping = socket.create_connection(("127.0.0.1", server.port))
    body = b'{"action": [0]}'
    stepping.sendall(
        b"POST /v1/instances/%s/step HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Content-Type: application/json\r\nContent-Length: %d\r\n\r\n%s" % (iid.encode(), len(body), body)
    )
    assert server.client().ok("GET", "/v1/health") == {"status": "ok"}  # the step is in
    server.proc.send_signal(signal.SIGTERM)
    server.proc.wait(60)
    _gone(workers)
    _raw_answer(stepping)  # closed, answered or not: no hang
    stepping.close()


def test_q_star_does_not_stall_other_clients(start_server):
    server = start_server("--q-star-max-work", str(10**10), "--shutdown-timeout", "1")
    c, other = server.client(), server.client()
    # 50 x 50 open grid, slip 0.75: at gamma 0.9999 value iteration takes minutes.
    grid = c.create(
        "RobotGridWorld-v0",
        kwargs={"rows": 50, "cols": 50, "walls": [], "start": [0, 0], "goal": [49, 49], "slip": 0.75},
    )
    cartpole = other.create("CartPole-v1", seed=0)
    other.reset(cartpole)
    answered = threading.Event()
    answers = []

    def q_star():
        try:
            answers.append(c.get(f"/v1/instances/{grid}/q_star?gamma=0.9999"))
        finally:
            answered.set()

    threading.Thread(target=q_star, daemon=True).start()
    probe = server.client()
    while probe.ok("GET", "/v1/info")["budget"]["env_threads"]["used"] == 0:
        assert not answered.is_set()  # Q* is under way once a thread is in it
    for t in range(10):
        assert probe.ok("GET", "/v1/health") == {"status": "ok"}
        r = other.step(cartpole, t % 2)
        if r["terminated"] or r["truncated"]:
            other.reset(cartpole)
    assert not answered.is_set()  # all of the above was answered while Q* computed
    assert probe.ok("GET", "/v1/info")["budget"]["env_threads"]["used"] == 1
    server.proc.send_signal(signal.SIGTERM)
    server.proc.wait(60)  # a Q* stuck in its thread does not hold up the exit
    assert answered.wait(60)
    _problem(answers[0], "shutting_down", 503)  # stopped mid-computation


def test_q_star_refuses_what_it_cannot_do_in_time(client):
    iid = client.create("RobotGridWorld-v0", kwargs={"slip": 0.75})
    r = client.get(f"/v1/instances/{iid}/q_star?gamma=0.9999999999")
    problem = _problem(r, "q_star_too_costly", 422)
    assert problem["work"] > problem["max_work"]
    client.reset(iid)  # the instance stays usable
    client.step(iid, 0)
    assert client.ok("GET", f"/v1/instances/{iid}/q_star?gamma=0.9")["gamma"] == 0.9


def test_a_flood_of_idle_connections_cannot_exhaust_the_descriptors(start_server):
    # 128 descriptors: the server keeps max_connections below that (64 here).
    server = start_server("--header-timeout", "0", command=["prlimit", "--nofile=128:128", "--", *PYTHON_SERVER])
    assert server.client().ok("GET", "/v1/info")["limits"]["max_connections"] == 64
    flood = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(150)]
    # Beyond the cap each one is told so and closed, not reset, nor left hanging.
    late = socket.create_connection(("127.0.0.1", server.port))
    problem = _problem_of(_raw_answer(late), 503, "too_many_connections")
    assert problem["limit"] == 64
    late.close()
    for sock in flood:
        sock.close()
    # Once the flood is gone, clients are served again.
    for _ in range(1000):
        probe = socket.create_connection(("127.0.0.1", server.port))
        probe.sendall(b"GET /v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        answer = _raw_answer(probe)
        probe.close()
        if answer.startswith(b"HTTP/1.1 200 "):
            break
        _problem_of(answer, 503, "too_many_connections")
    else:
        pytest.fail("no client was served after the flood closed")
    assert server.proc.poll() is None


def test_a_browser_simple_request_creates_nothing_and_gets_no_cors(client):
    # What a web page may send to any origin without a preflight: a text/plain POST.
    def listed():
        return [i["instance_id"] for i in client.ok("GET", "/v1/instances")["instances"]]

    before = listed()
    r = client.post(
        "/v1/instances",
        raw=b'{"env_id": "CartPole-v1"}',
        headers={"Content-Type": "text/plain", "Origin": "http://evil.example"},
    )
    _problem(r, "unsupported_media_type", 415)
    assert not any(name.startswith("access-control-") for name in r.headers)
    assert listed() == before
    r = client.get("/v1/info", headers={"Origin": "http://evil.example"})
    assert r.status == 200 and not any(name.startswith("access-control-") for name in r.headers)


def test_a_hung_env_call_times_out_and_its_thread_is_left_alone(start_server, tmp_path):
    # Slow-v0's step lasts until the gate file exists (plugins/plugin_envs.py).
    gate = tmp_path / "gate"
    server = start_server("--allow", "test/Slow-v0", "--call-timeout", "1", env={"ENV_SERVER_TEST_GATE": str(gate)})
    c = server.client()
    iid = c.create("test/Slow-v0")
    c.reset(iid)
    problem = _problem(c.post(f"/v1/instances/{iid}/step", {"action": 0}), "env_timeout", 504)
    assert problem["instance_id"] == iid
    # DELETE does not wait for the thread, which is still inside the step.
    assert c.request("DELETE", f"/v1/instances/{iid}").status == 204
    c.created.clear()
    assert c.ok("GET", "/v1/info")["budget"]["env_threads"]["used"] == 1
    other = c.create("CartPole-v1")
    c.reset(other)
    c.step(other, 0)
    gate.touch()  # the step returns, to nobody
    for _ in range(1000):  # bounds the wait only
        if c.ok("GET", "/v1/info")["budget"]["env_threads"]["used"] == 0:
            break
        time.sleep(0.01)
    else:
        pytest.fail("the step's thread never came back")
    c.close()
