"""The Rust server (env-server-rs) under a client that stalls or floods it, over real
sockets: test_hardening.py's cases that apply to a server without worker processes.

Each test runs its own env-server-rs process (stopped by its pid at teardown). A deadline
check allows wide margins: "closed within 30 s" of a 1 s deadline, never a speed bound.
"""

import json
import socket
import time

import pytest
from conftest import RUST_SERVER, RUST_SERVER_BIN

HEALTH = b"GET /v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"


@pytest.fixture
def start_rust(start_server):
    if not RUST_SERVER_BIN.exists():
        pytest.fail(
            f"no {RUST_SERVER_BIN}: cargo build --release -p env-server-rs (make test does), or set ENV_SERVER_RS"
        )
    return lambda *args, limit=None: start_server(
        *args, command=[*(["prlimit", f"--nofile={limit}:{limit}", "--"] if limit else []), *RUST_SERVER]
    )


def _connect(server) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port))
    sock.settimeout(60)  # only bounds a server that never acts
    return sock


def _until_closed(sock: socket.socket) -> tuple[bytes, float]:
    """Everything the server sends until it closes the connection, and how long that took."""
    start = time.monotonic()
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data, time.monotonic() - start


def _answer(sock: socket.socket) -> bytes:
    """One answer with a Content-Length body, the connection left open."""
    data = b""
    while b"\r\n\r\n" not in data:
        data += sock.recv(65536) or pytest.fail(f"closed mid-head: {data!r}")
    head, _, body = data.partition(b"\r\n\r\n")
    length = next(
        (int(line.split(b":")[1]) for line in head.split(b"\r\n") if line.lower().startswith(b"content-length:")), 0
    )
    while len(body) < length:
        body += sock.recv(65536) or pytest.fail("closed mid-body")
    return head + b"\r\n\r\n" + body


def _problem_of(raw: bytes, status: int, code: str) -> dict:
    head, _, body = raw.partition(b"\r\n\r\n")
    assert head.startswith(f"HTTP/1.1 {status} ".encode()), raw
    assert b"content-type: application/problem+json" in head.lower(), raw
    problem = json.loads(body)
    assert problem["code"] == code, problem
    return problem


def test_a_slow_head_is_cut_off_at_the_head_deadline_not_the_keep_alive(start_rust):
    server = start_rust("--header-timeout", "1", "--keep-alive-timeout", "120")
    limits = server.client().ok("GET", "/v1/info")["limits"]
    assert (limits["header_timeout_s"], limits["keep_alive_timeout_s"]) == (1.0, 120.0)
    silent = _connect(server)
    half_head = _connect(server)
    half_head.sendall(b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    # Between requests the head deadline does not run: past it, the connection still serves.
    kept = _connect(server)
    kept.sendall(HEALTH)
    assert _answer(kept).startswith(b"HTTP/1.1 200 ")
    for sock in (silent, half_head):
        answer, waited = _until_closed(sock)
        assert answer == b"" and waited < 30, (answer, waited)
        sock.close()
    kept.sendall(HEALTH)
    assert _answer(kept).startswith(b"HTTP/1.1 200 ")
    kept.close()


def test_an_idle_connection_is_closed_at_the_keep_alive_deadline(start_rust):
    server = start_rust("--header-timeout", "60", "--keep-alive-timeout", "1")
    sock = _connect(server)
    sock.sendall(HEALTH)
    assert _answer(sock).startswith(b"HTTP/1.1 200 ")
    answer, waited = _until_closed(sock)
    assert answer == b"" and waited < 30, (answer, waited)
    sock.close()


def test_connections_over_the_cap_are_answered_503_and_closed(start_rust):
    server = start_rust("--max-connections", "4", "--header-timeout", "0")
    # No other client: its connection would count, and could close at any time.
    held = [_connect(server) for _ in range(4)]
    held[0].sendall(b"GET /v1/info HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    info = json.loads(_answer(held[0]).partition(b"\r\n\r\n")[2])
    assert info["limits"]["max_connections"] == 4
    late = _connect(server)
    answer, _ = _until_closed(late)
    problem = _problem_of(answer, 503, "too_many_connections")
    assert problem["limit"] == 4 and "4 connections" in problem["detail"]
    late.close()
    # The held ones are still served; once one closes, a newcomer is too.
    held[1].sendall(HEALTH)
    assert _answer(held[1]).startswith(b"HTTP/1.1 200 ")
    held.pop().close()
    for _ in range(1000):  # bounds the wait only
        probe = _connect(server)
        probe.sendall(HEALTH)
        answer = _answer(probe)
        probe.close()
        if answer.startswith(b"HTTP/1.1 200 "):
            break
        _problem_of(answer, 503, "too_many_connections")
    else:
        pytest.fail("no newcomer was served after a connection closed")
    for sock in held:
        sock.close()


def test_the_default_cap_is_below_the_open_file_limit(start_rust):
    # 128 descriptors: the cap is 64 (the Python server's rule), and a flood of 150 idle
    # connections leaves the server able to refuse, then to serve once they are gone.
    server = start_rust("--header-timeout", "0", limit=128)
    assert server.client().ok("GET", "/v1/info")["limits"]["max_connections"] == 64
    flood = [_connect(server) for _ in range(150)]
    late = _connect(server)
    assert _problem_of(_until_closed(late)[0], 503, "too_many_connections")["limit"] == 64
    late.close()
    for sock in flood:
        sock.close()
    for _ in range(1000):
        probe = _connect(server)
        probe.sendall(HEALTH)
        answer = _answer(probe)
        probe.close()
        if answer.startswith(b"HTTP/1.1 200 "):
            break
    else:
        pytest.fail("no client was served after the flood closed")
    assert server.proc.poll() is None


def _head_and_get(server, path: str) -> tuple[bytes, bytes]:
    sock = _connect(server)
    sock.sendall(f"HEAD {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
    both, _ = _until_closed(sock)
    sock.close()
    # The HEAD answer has no body: the GET's status line follows its blank line at once.
    head, _, get = both.partition(b"\r\n\r\n")
    return head, get


def _headers(head: bytes) -> dict:
    lines = head.split(b"\r\n")[1:]
    return {k.lower(): v.strip() for k, v in (line.split(b":", 1) for line in lines) if k.lower() != b"date"}


def test_head_is_get_without_the_body_and_405_where_get_is_not_allowed(start_rust):
    server = start_rust()
    for path in ("/v1/health", "/v1/info", "/v1/envs/CartPole-v1"):
        head, get = _head_and_get(server, path)
        get_head, _, body = get.partition(b"\r\n\r\n")
        assert head.split(b"\r\n")[0] == get_head.split(b"\r\n")[0] == b"HTTP/1.1 200 OK", (head, get)
        expected = _headers(get_head)
        expected.pop(b"connection")
        assert _headers(head) == expected and int(expected[b"content-length"]) == len(body) > 0
    head, get = _head_and_get(server, "/v1/instances/x/step")
    assert head.startswith(b"HTTP/1.1 405 ") and _headers(head)[b"allow"] == b"POST", head
    assert get.startswith(b"HTTP/1.1 405 ")


def _instances(server) -> list[str]:
    return [i["instance_id"] for i in server.client().ok("GET", "/v1/instances")["instances"]]


def test_a_half_sent_body_is_answered_408_creates_nothing_and_stalls_no_one(start_rust):
    server = start_rust("--body-timeout", "1")
    stalled = _connect(server)
    stalled.sendall(
        b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n"
        b'{"env_id": '
    )
    # While it stalls, another client is served in full.
    c = server.client()
    iid = c.create("CartPole-v1")
    c.reset(iid)
    c.step(iid, 0)
    answer, waited = _until_closed(stalled)
    assert "body" in _problem_of(answer, 408, "request_timeout")["detail"] and waited < 30
    stalled.close()
    assert _instances(server) == [iid]


def test_a_body_over_the_limit_is_refused_from_its_head(start_rust):
    server = start_rust("--max-body-bytes", "1000")
    sock = _connect(server)
    # The head alone: the answer cannot wait for a body that is never sent.
    sock.sendall(
        b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Content-Type: application/json\r\nContent-Length: 1000000\r\n\r\n"
    )
    assert _problem_of(_answer(sock), 413, "body_too_large")["limit"] == 1000
    sock.close()
    assert _instances(server) == []


def test_an_oversize_head_and_a_malformed_one_are_refused_and_closed(start_rust):
    server = start_rust()
    # 100 x 1 KiB headers, never ended: over the 64 KiB cap on a request head.
    oversize = _connect(server)
    oversize.sendall(HEALTH[:-2] + b"".join(b"X-Pad-%d: %s\r\n" % (i, b"a" * 1024) for i in range(100)))
    malformed = _connect(server)
    malformed.sendall(b"GARBAGE\r\n\r\n")
    # hyper's own answers, without a problem body (docs/RUST_SERVER.md).
    for sock, status in ((oversize, 431), (malformed, 400)):
        answer, waited = _until_closed(sock)
        assert answer.startswith(f"HTTP/1.1 {status} ".encode()) and waited < 30, answer
        sock.close()
    # A head just under the cap is served.
    sock = _connect(server)
    sock.sendall(HEALTH[:-2] + b"".join(b"X-Pad-%d: %s\r\n" % (i, b"a" * 1024) for i in range(60)) + b"\r\n")
    assert _answer(sock).startswith(b"HTTP/1.1 200 ")
    sock.close()


@pytest.mark.parametrize(
    ("hosts", "status", "code"),
    [
        ([b"rebound.example"], 421, "host_not_allowed"),
        ([b"127.0.0.1:1", b"localhost"], 400, "invalid_request"),
        ([], 400, "invalid_request"),
    ],
)
def test_a_request_not_named_to_this_server_is_refused_before_anything(start_rust, hosts, status, code):
    server = start_rust()
    sock = _connect(server)
    head = b"".join(b"Host: %s\r\n" % h for h in hosts)
    body = b'{"env_id": "CartPole-v1"}'
    sock.sendall(
        b"POST /v1/instances HTTP/1.1\r\n" + head + b"Content-Type: application/json\r\n"
        b"Content-Length: %d\r\nConnection: close\r\n\r\n" % len(body) + body
    )
    answer, _ = _until_closed(sock)
    sock.close()
    problem = _problem_of(answer, status, code)
    if hosts == [b"rebound.example"]:
        assert problem["host"] == "rebound.example"
    assert _instances(server) == []


def test_a_browser_simple_request_creates_nothing_and_gets_no_cors(start_rust):
    server = start_rust()
    # A client each: the server may close a connection whose body it did not read.
    r = server.client().post(
        "/v1/instances",
        raw=b'{"env_id": "CartPole-v1"}',
        headers={"Content-Type": "text/plain", "Origin": "http://evil.example"},
    )
    assert r.status == 415 and r.json["code"] == "unsupported_media_type", r
    assert not any(name.startswith("access-control-") for name in r.headers)
    assert _instances(server) == []
    r = server.client().get("/v1/info", headers={"Origin": "http://evil.example"})
    assert r.status == 200 and not any(name.startswith("access-control-") for name in r.headers)


def test_shutdown_finishes_the_request_in_flight_and_waits_for_nothing_else(start_rust):
    # The grace for requests in flight is 10 s; a head still coming (its deadline 60 s)
    # and an idle connection are not waited for, the half-sent body is (its deadline 1 s).
    server = start_rust("--header-timeout", "60", "--body-timeout", "1")
    idle = _connect(server)
    idle.sendall(HEALTH)
    assert _answer(idle).startswith(b"HTTP/1.1 200 ")
    half_head = _connect(server)
    half_head.sendall(b"GET /v1/health HTTP/1.1\r\n")
    in_flight = _connect(server)
    in_flight.sendall(
        b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n"
        b'{"env_id": '
    )
    time.sleep(0.2)  # lets the server read the heads
    start = time.monotonic()
    server.proc.terminate()
    assert server.proc.wait(30) == 0
    assert time.monotonic() - start < 8, "it waited out the grace"
    assert _until_closed(idle)[0] == b"" and _until_closed(half_head)[0] == b""
    _problem_of(_until_closed(in_flight)[0], 408, "request_timeout")
    for sock in (idle, half_head, in_flight):
        sock.close()
