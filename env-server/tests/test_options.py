"""Server options, each on its own short-lived server."""

import http.client
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from conftest import PYTHON_SERVER, Server, alive, descendants, env_path


def test_token_from_the_environment_and_small_limits(start_server):
    server = start_server(
        "--max-instances",
        "2",
        "--max-body-bytes",
        "300",
        "--debug",
        "--allow",
        "test/Raising-v0",
        env={"ENV_SERVER_TOKEN": "s3cret"},
    )
    anonymous, wrong, good = server.client(), server.client("nope"), server.client("s3cret")
    assert anonymous.get("/v1/health").status == 200
    for c in (anonymous, wrong):
        r = c.get("/v1/info")
        assert r.status == 401 and r.json["code"] == "unauthorized"
        assert r.headers["www-authenticate"] == "Bearer"
        assert c.get("/v1/nothing-here").status == 401
    info = good.ok("GET", "/v1/info")
    assert info["auth_required"] is True
    assert info["limits"]["max_instances"] == 2 and info["limits"]["max_body_bytes"] == 300

    a, b = good.create(), good.create()
    r = good.post("/v1/instances", {"env_id": "CartPole-v1"})
    assert r.status == 429 and (r.json["code"], r.json["limit"]) == ("too_many_instances", 2)
    good.request("DELETE", f"/v1/instances/{a}")
    good.create()

    big = {"action": 0, "pad": "x" * 400}
    r = good.post(f"/v1/instances/{b}/step", big)
    assert r.status == 413 and (r.json["code"], r.json["limit"]) == ("body_too_large", 300)
    # No Content-Length: the streamed bytes are counted.
    good.conn.putrequest("POST", f"/v1/instances/{b}/reset")
    good.conn.putheader("Authorization", "Bearer s3cret")
    good.conn.putheader("Transfer-Encoding", "chunked")
    good.conn.endheaders()
    for _ in range(4):
        good.conn.send(b"64\r\n" + b" " * 100 + b"\r\n")
    good.conn.send(b"0\r\n\r\n")
    response = good.conn.getresponse()
    assert response.status == 413 and b"body_too_large" in response.read()

    good.request("DELETE", f"/v1/instances/{b}")
    c = server.client("s3cret")
    iid = c.create("test/Raising-v0")
    c.reset(iid)
    r = c.post(f"/v1/instances/{iid}/step", {"action": 1})
    assert r.status == 500 and "step asked to raise" in r.json["traceback"]


def test_idle_instances_are_reaped_and_used_ones_kept(start_server, tmp_path):
    allow = tmp_path / "allow.txt"
    allow.write_text("# extra ids\ntest/Hid*   # a pattern\n\n")
    server = start_server(
        "--idle-timeout", "0.6", "--token", "flag-token", "--allowlist-file", str(allow), "--allow", "Acrobot-v1"
    )
    c = server.client("flag-token")
    assert c.ok("GET", "/v1/info")["limits"]["idle_timeout_s"] == 0.6
    ids = {e["id"] for e in c.ok("GET", "/v1/envs")["envs"]}
    assert {"test/Hidden-v0", "Acrobot-v1", "CartPole-v1"} <= ids
    assert c.get(env_path("test/Hidden-v0")).status == 200
    idle, used = c.create("test/Hidden-v0"), c.create("Acrobot-v1")

    def listed() -> list[str]:  # listing touches no instance
        return [i["instance_id"] for i in c.ok("GET", "/v1/instances")["instances"]]

    # Touch `used` every 0.1 s until the reaper has closed `idle` (made just before it,
    # so `used` has then outlived the timeout too); 60 s only bounds the wait.
    deadline = time.monotonic() + 60
    while idle in listed():
        assert time.monotonic() < deadline, "the idle instance was never reaped"
        assert c.get(f"/v1/instances/{used}").status == 200
        time.sleep(0.1)
    assert c.get(f"/v1/instances/{used}").status == 200
    r = c.post(f"/v1/instances/{idle}/reset", {})
    assert r.status == 404 and r.json["code"] == "unknown_instance"
    assert listed() == [used]


def test_allow_host_admits_names_and_name_port_pairs(start_server):
    server = start_server(
        "--allow-host",
        "gpu-box",
        "--allow-host",
        "Lab.Example:9000",
        "--allow-host",
        "::2",
        "--token",
        "t0ken",
        env={"ENV_SERVER_ALLOW_HOSTS": "env.example, other.example:1"},
    )
    c = server.client("t0ken")
    for host, status in (
        ("gpu-box", 200),
        ("GPU-BOX:8000", 200),
        ("lab.example:9000", 200),
        ("lab.example:9001", 421),
        ("lab.example", 421),
        ("[::2]:5", 200),
        ("env.example", 200),
        ("other.example:1", 200),
        ("other.example", 421),
        ("localhost", 200),
        ("evil.example", 421),
    ):
        r = c.get("/v1/info", headers={"Host": host})
        assert r.status == status, (host, r)
    # The Host comes first: a stranger learns nothing, not even that a token is needed.
    r = server.client().get("/v1/info", headers={"Host": "evil.example"})
    assert (r.status, r.json["code"]) == (421, "host_not_allowed")


@pytest.mark.parametrize(
    "flags, env",
    [
        (["--allow-host", "a:b"], {}),
        (["--allow-host", "x:1:y"], {}),
        ([], {"ENV_SERVER_ALLOW_HOSTS": "ok.example,[::1"}),
    ],
)
def test_a_malformed_allowed_host_is_refused_at_start(flags, env):
    done = subprocess.run(
        [sys.executable, "-m", "env_server", "serve", "--port", "0", *flags],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **env},
    )
    assert done.returncode != 0 and done.stdout == ""
    assert "--allow-host" in done.stderr or "ENV_SERVER_ALLOW_HOSTS" in done.stderr


def _serve(*args: str, token: str | None = None, env: dict[str, str] | None = None) -> subprocess.Popen:
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("ENV_SERVER_")}, **(env or {})}
    if token:
        env["ENV_SERVER_TOKEN"] = token
    return subprocess.Popen(
        [*PYTHON_SERVER, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _first_line(proc: subprocess.Popen) -> str:
    line: list[str] = []
    reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(60)
    assert line, "no readiness line within 60 s"
    return line[0].strip()


def _stop(proc: subprocess.Popen) -> str:
    """SIGTERM by pid; the stderr it wrote."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def test_a_non_loopback_bind_without_a_token_is_refused():
    proc = _serve("--host", "0.0.0.0")
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode != 0 and out == ""
    assert "refusing to listen on 0.0.0.0:" in err and "not a loopback address" in err
    assert "ENV_SERVER_TOKEN" in err and "--insecure-no-token" in err


@pytest.mark.parametrize(
    "args, token, warned",
    [
        (["--host", "0.0.0.0", "--insecure-no-token"], None, True),
        (["--host", "0.0.0.0"], "s3cret", False),
        (["--host", "127.0.0.2"], None, False),  # all of 127/8 is loopback
    ],
)
def test_a_non_loopback_bind_serves_with_a_token_or_the_insecure_flag(args, token, warned):
    proc = _serve(*args, token=token)
    try:
        line = _first_line(proc)
        address = args[1]
        assert line.startswith(f"env-server listening on http://{address}:"), line
        port = int(line.rsplit(":", 1)[1])
        conn = http.client.HTTPConnection("127.0.0.2" if address == "127.0.0.2" else "127.0.0.1", port, timeout=30)
        conn.request("GET", "/v1/info", headers={"Authorization": f"Bearer {token}"} if token else {})
        response = conn.getresponse()
        assert response.status == 200, response.read()  # 127.0.0.2: its --host is a Host answered
        conn.close()
    finally:
        err = _stop(proc)
    assert ("WARNING" in err and "no token" in err and "0.0.0.0" in err) == warned, err


def test_the_insecure_switch_has_an_environment_form():
    proc = _serve("--host", "0.0.0.0", env={"ENV_SERVER_INSECURE_NO_TOKEN": "1"})
    try:
        assert _first_line(proc).startswith("env-server listening on http://0.0.0.0:")
    finally:
        err = _stop(proc)
    assert "WARNING" in err and "no token" in err, err


@pytest.mark.parametrize("value", ["0", "false", "maybe"])
def test_an_insecure_switch_that_is_off_or_unclear_still_refuses(value):
    proc = _serve("--host", "0.0.0.0", env={"ENV_SERVER_INSECURE_NO_TOKEN": value})
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode != 0 and out == ""
    expected = "is not one of" if value == "maybe" else "refusing to listen on 0.0.0.0:"
    assert expected in err, err


def test_a_token_file_guards_the_server(tmp_path):
    """ENV_SERVER_TOKEN_FILE (a Docker or Kubernetes secret) sets the token."""
    secret = tmp_path / "env_token"
    secret.write_text("from-a-file\n")
    proc = _serve("--host", "0.0.0.0", env={"ENV_SERVER_TOKEN_FILE": str(secret)})
    try:
        port = int(_first_line(proc).rsplit(":", 1)[1])
        statuses = []
        for auth in ({}, {"Authorization": "Bearer from-a-file"}):
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
            conn.request("GET", "/v1/info", headers=auth)
            statuses.append(conn.getresponse().status)
            conn.close()
    finally:
        err = _stop(proc)
    assert statuses == [401, 200], err
    assert "WARNING" not in err, err


@pytest.mark.parametrize("content", [None, "\n"])
def test_a_missing_or_empty_token_file_is_refused_at_start(tmp_path, content):
    secret = tmp_path / "env_token"
    if content is not None:
        secret.write_text(content)
    proc = _serve(env={"ENV_SERVER_TOKEN_FILE": str(secret)})
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode != 0 and out == ""
    assert "ENV_SERVER_TOKEN_FILE" in err and str(secret) in err, err


def test_http_problems_without_busy_poll(start_server):
    """--busy-poll 0 runs the plain protocol class: its own 400s are problem+json too."""
    server = start_server("--busy-poll", "0")
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(b"GARBAGE\r\n\r\n")
        answer = b"".join(iter(lambda: s.recv(65536), b""))
    assert answer.startswith(b"HTTP/1.1 400 ") and b"content-type: application/problem+json" in answer
    assert b'"code":"invalid_request"' in answer


def test_default_allowlist_refuses_other_registered_ids(server):
    r = server.client().get(env_path("Acrobot-v1"))
    assert r.status == 404 and r.json["code"] == "unknown_env"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_shut_down_cleanly_with_worker_processes(start_server, sig):
    server = start_server()
    c = server.client()
    c.create("CartPole-v1", num_envs=2, vectorization="async")
    workers = descendants(server.proc.pid)
    assert len(workers) >= 2
    server.proc.send_signal(sig)
    server.proc.wait(20)
    deadline = time.monotonic() + 10
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(p) for p in workers)
    assert "Traceback" not in "".join(server.stderr)


def test_exit_with_parent_and_a_fixed_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    launcher = textwrap.dedent(f"""
        import subprocess, sys
        p = subprocess.Popen([sys.executable, "-m", "env_server", "serve", "--port", "{port}",
                              "--exit-with-parent"], stdout=subprocess.PIPE, text=True)
        print(p.pid, p.stdout.readline().strip(), flush=True)
    """)
    # The server's stderr must not hold a pipe of ours open: it outlives the launcher.
    out = subprocess.run(
        [sys.executable, "-c", launcher], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, timeout=60
    ).stdout.split(maxsplit=1)
    pid, line = int(out[0]), out[1].strip()
    assert line == f"env-server listening on http://127.0.0.1:{port}"
    deadline = time.monotonic() + 10
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(pid)


def test_help_explains_the_flags():
    out = subprocess.run(
        [sys.executable, "-m", "env_server", "serve", "--help"], capture_output=True, text=True, timeout=60
    ).stdout
    for flag in (
        "--host",
        "--port",
        "--token",
        "--allow",
        "--allow-host",
        "--allowlist-file",
        "--insecure-no-token",
        "--max-instances",
        "ENV_SERVER_ALLOW_HOSTS",
        "--max-body-bytes",
        "--max-num-envs",
        "--idle-timeout",
        "--debug",
        "--exit-with-parent",
        "--log-level",
        "ENV_SERVER_PLUGINS",
        "ENV_SERVER_TOKEN",
        "--max-observation-bytes",
        "--max-worker-processes",
        "--max-response-bytes",
        "--q-star-max-work",
        "--call-timeout",
        "--env-threads",
        "--header-timeout",
        "--body-timeout",
        "--keep-alive-timeout",
        "--max-connections",
        "--shutdown-timeout",
    ):
        assert flag in out


def test_a_bad_port_fails_without_a_readiness_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(RuntimeError, match="no readiness line"):
            Server("--port", str(s.getsockname()[1]))
