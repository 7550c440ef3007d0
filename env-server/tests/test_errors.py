"""The error table of protocol/PROTOCOL.md: each code, its status and its extra members."""

import json
import os
import signal
import socket
import time

import gymnasium
import pytest
from conftest import alive, descendants, env_path
from env_server import errors, tensors


def _problem(r, code):
    assert r.headers["content-type"] == "application/problem+json", r
    body = r.json
    cls = next(c for c in errors.ALL if c.code == code)
    assert (r.status, body["status"], body["code"]) == (cls.status, cls.status, code), r
    assert body["type"] == f"urn:env-server:problem:{code}"
    assert body["title"] == cls.title and body["detail"]
    return body


@pytest.mark.parametrize(
    "path",
    [
        "/",
        "/v1",
        "/v2/health",
        "/v1/instances/abc/step/x",
        "/v1/instances//step",
        "/v1/envs/",
        "/v1/instances/abc/nope",
    ],
)
def test_not_found(client, path):
    _problem(client.get(path), "not_found")


@pytest.mark.parametrize(
    "host",
    [
        "evil.example",
        "evil.example:{port}",
        "localhost.evil.example",
        "127.0.0.1.nip.io:{port}",
        "0.0.0.0:{port}",
        "::1",
        "[::2]",
        "localhost:http",
        "[::1]x",
        "localhost/",
        "",
    ],
)
def test_a_host_not_on_the_list_is_refused(server, client, host):
    """DNS rebinding: a page whose name now resolves to 127.0.0.1 still sends its own name."""
    host = host.format(port=server.port)
    for method, path in (
        ("GET", "/v1/health"),
        ("GET", "/v1/instances"),
        ("POST", "/v1/instances"),
        ("GET", "/v1/nothing-here"),
    ):
        before = len(client.ok("GET", "/v1/instances")["instances"])
        r = client.request(method, path, {"env_id": "CartPole-v1"}, headers={"Host": host})
        assert _problem(r, "host_not_allowed")["host"] == host
        assert len(client.ok("GET", "/v1/instances")["instances"]) == before


@pytest.mark.parametrize(
    "host",
    [
        "localhost",
        "localhost:{port}",
        "LocalHost:{port}",
        "127.0.0.1",
        "127.0.0.1:{port}",
        "127.0.0.1:1",
        "[::1]",
        "[::1]:{port}",
    ],
)
def test_loopback_hosts_are_answered(server, client, host):
    r = client.get("/v1/info", headers={"Host": host.format(port=server.port)})
    assert r.status == 200, r


@pytest.mark.parametrize("host_lines", [b"", b"Host: localhost\r\nHost: localhost\r\n"])
def test_no_host_or_two_are_invalid_requests(server, host_lines):
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(b"GET /v1/health HTTP/1.1\r\n" + host_lines + b"Connection: close\r\n\r\n")
        data = b"".join(iter(lambda: s.recv(65536), b""))
    head, _, body = data.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 400 ") and b"content-type: application/problem+json" in head
    assert json.loads(body)["code"] == "invalid_request"


def raw_request(port: int, data: bytes) -> tuple[int, dict[str, str], bytes]:
    """Send bytes as they are; (status, headers, body) of the answer, read to the close."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(data)
        answer = b"".join(iter(lambda: s.recv(65536), b""))
    head, _, body = answer.partition(b"\r\n\r\n")
    status_line, *lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines)
    return int(status_line.split()[1]), headers, body


MALFORMED = {
    "garbage request line": b"GARBAGE\r\n\r\n",
    "bad header name": b"GET /v1/health HTTP/1.1\r\nHost: localhost\r\nBad Header: y\r\n\r\n",
    "control char in a value": b"GET /v1/health HTTP/1.1\r\nHost: localhost\r\nX: a\x01b\r\n\r\n",
    "two Content-Lengths": b"POST /v1/instances HTTP/1.1\r\nHost: localhost\r\n"
    b"Content-Length: 2\r\nContent-Length: 3\r\n\r\n{}",
    "Content-Length and chunked": b"POST /v1/instances HTTP/1.1\r\nHost: localhost\r\n"
    b"Content-Length: 3\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n",
    "bad chunk size": b"POST /v1/instances HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json"
    b"\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n{}\r\n0\r\n\r\n",
    "non-ASCII path": b"GET /v1/\xff HTTP/1.1\r\nHost: localhost\r\n\r\n",
    "HTTP/2 preface": b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n",
}


@pytest.mark.parametrize("data", MALFORMED.values(), ids=MALFORMED.keys())
def test_requests_http_cannot_parse_are_invalid_request_problems(server, client, data):
    """uvicorn's own 400 (text/plain by default) comes as problem+json; the server goes on."""
    status, headers, body = raw_request(server.port, data)
    assert (status, headers["content-type"], headers["connection"]) == (400, "application/problem+json", "close")
    problem = json.loads(body)
    assert problem["code"] == "invalid_request" and problem["status"] == 400
    assert problem["detail"].startswith("the request is not valid HTTP/1.1")
    assert client.get("/v1/health").status == 200


@pytest.mark.parametrize(
    "data, status, code",
    [
        (b"GET /v2 HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n", 404, "not_found"),
        (b"OPTIONS /v1/info HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n", 405, "method_not_allowed"),
        (
            b"POST /v1/instances HTTP/1.1\r\nHost: localhost\r\nContent-Length: 99999999\r\nConnection: close\r\n\r\n",
            413,
            "body_too_large",
        ),
        (
            b"POST /v1/instances HTTP/1.1\r\nHost: localhost\r\nContent-Type: text/plain\r\n"
            b"Content-Length: 2\r\nConnection: close\r\n\r\n{}",
            415,
            "unsupported_media_type",
        ),
        (b"GET /v1/info HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n", 421, "host_not_allowed"),
        (b"GET /v1/info HTTP/1.0\r\n\r\n", 400, "invalid_request"),  # no Host
    ],
)
def test_the_http_layer_answers_problems(server, data, status, code):
    got, headers, body = raw_request(server.port, data)
    assert (got, headers["content-type"]) == (status, "application/problem+json")
    assert json.loads(body)["code"] == code


@pytest.mark.parametrize(
    "method, path, allowed",
    [
        ("POST", "/v1/health", ["GET"]),
        ("DELETE", "/v1/instances", ["GET", "POST"]),
        ("GET", "/v1/instances/abc/step", ["POST"]),
        ("PUT", "/v1/instances/abc", ["DELETE", "GET"]),
        ("POST", "/v1/envs/CartPole-v1", ["GET"]),
    ],
)
def test_method_not_allowed(client, method, path, allowed):
    r = client.request(method, path, {})
    body = _problem(r, "method_not_allowed")
    assert body["allowed"] == allowed
    assert r.headers["allow"] == ", ".join(allowed)


@pytest.mark.parametrize(
    "raw, field",
    [
        (b"{not json", None),
        (b"[1, 2]", None),
        (b'"CartPole-v1"', None),
        (b"", None),
        (b'{"env_id": "CartPole-v1", "colour": "red"}', "colour"),
        (b"{}", "env_id"),
        (b'{"env_id": 7}', "env_id"),
        (b'{"env_id": "CartPole-v1", "seed": "1"}', "seed"),
        (b'{"env_id": "CartPole-v1", "seed": -1}', "seed"),
        (b'{"env_id": "CartPole-v1", "seed": true}', "seed"),
        (b'{"env_id": "CartPole-v1", "kwargs": []}', "kwargs"),
        (b'{"env_id": "CartPole-v1", "num_envs": 0}', "num_envs"),
        (b'{"env_id": "CartPole-v1", "num_envs": 257}', "num_envs"),
        (b'{"env_id": "CartPole-v1", "num_envs": 2.0}', "num_envs"),
        (b'{"env_id": "CartPole-v1", "vectorization": "gpu"}', "vectorization"),
        (b'{"env_id": "CartPole-v1", "tensor_encoding": "hex"}', "tensor_encoding"),
        (b'{"env_id": "CartPole-v1", "observation": "pixels"}', "observation"),
        (b'{"env_id": "CartPole-v1", "observation": {"mode": "depth"}}', "observation.mode"),
        (b'{"env_id": "CartPole-v1", "observation": {"width": 0}}', "observation.width"),
        (b'{"env_id": "CartPole-v1", "observation": {"height": 5000}}', "observation.height"),
        (b'{"env_id": "CartPole-v1", "observation": {"grayscale": 1}}', "observation.grayscale"),
        (b'{"env_id": "CartPole-v1", "observation": {"zoom": 2}}', "observation.zoom"),
    ],
)
def test_invalid_create_requests(client, raw, field):
    before = len(client.ok("GET", "/v1/instances")["instances"])
    body = _problem(client.post("/v1/instances", raw=raw), "invalid_request")
    assert body.get("field") == field
    assert len(client.ok("GET", "/v1/instances")["instances"]) == before


@pytest.fixture
def cartpole(client):
    iid = client.create("CartPole-v1", seed=0)
    client.reset(iid)
    return iid


@pytest.mark.parametrize(
    "route, raw, field",
    [
        ("reset", b'{"seed": "7"}', "seed"),
        ("reset", b'{"seed": [1, 2]}', "seed"),
        ("reset", b'{"options": 3}', "options"),
        ("reset", b'{"seeds": 3}', "seeds"),
        ("step", b"{}", "action"),
        ("step", b'{"action": 1, "extra": 2}', "extra"),
        ("step", b"[1]", None),
    ],
)
def test_invalid_instance_requests(client, cartpole, route, raw, field):
    body = _problem(client.post(f"/v1/instances/{cartpole}/{route}", raw=raw), "invalid_request")
    assert body.get("field") == field


def test_malformed_tensor_action_is_an_invalid_request(client):
    iid = client.create("Pendulum-v1")
    client.reset(iid)
    for action, field in [
        ({"dtype": "float32", "shape": [1]}, "action"),
        ({"dtype": "float32", "shape": [1], "b64": "!!"}, "action.b64"),
        ({"dtype": "float32", "shape": [2], "data": [0.0]}, "action.data"),
    ]:
        r = client.post(f"/v1/instances/{iid}/step", {"action": action})
        assert _problem(r, "invalid_request")["field"] == field
    assert client.ok("GET", f"/v1/instances/{iid}")["episode_steps"] == 0


def test_a_deeply_nested_action_is_still_an_invalid_action(client):
    iid = client.create("Pendulum-v1")
    client.reset(iid)
    r = client.post(f"/v1/instances/{iid}/step", raw=b'{"action": ' + b"[" * 300 + b"]" * 300 + b"}")
    body = _problem(r, "invalid_action")
    assert (body["reason"], body["value"]) == ("wrong_shape", None)


@pytest.mark.parametrize(
    "query, field",
    [
        ("?index=1", "index"),
        ("?index=x", "index"),
        ("?index=-1", "index"),
        ("?scale=2", "scale"),
        ("?index=" + "9" * 5000, "index"),
        ("?index=0&index=0", "index"),
    ],
)
def test_bad_render_queries(client, cartpole, query, field):
    body = _problem(client.get(f"/v1/instances/{cartpole}/render{query}"), "invalid_request")
    assert body["field"] == field


@pytest.mark.parametrize("query", ["", "?gamma=1", "?gamma=-0.1", "?gamma=nan", "?gamma=x", "?gamma=0.9&index=0"])
def test_bad_q_star_queries(client, query):
    iid = client.create("RobotGridWorld-v0")
    body = _problem(client.get(f"/v1/instances/{iid}/q_star{query}"), "invalid_request")
    assert body["field"] in ("gamma", "index")


@pytest.mark.parametrize(
    "content_type",
    [
        "text/plain",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
        None,
        "application/json; charset=latin-1",
        "application/json-seq",
        "application/problem+json",
    ],
)
def test_a_body_that_is_not_declared_json_is_unsupported(client, content_type):
    """What a browser sends cross-origin without a preflight (text/plain, forms) creates nothing."""
    before = len(client.ok("GET", "/v1/instances")["instances"])
    r = client.post("/v1/instances", {"env_id": "CartPole-v1"}, headers={"Content-Type": content_type})
    _problem(r, "unsupported_media_type")
    assert len(client.ok("GET", "/v1/instances")["instances"]) == before


def test_json_content_types_and_body_less_posts_are_accepted(client, cartpole):
    for content_type in ("application/json", "application/json; charset=utf-8", 'Application/JSON;charset="UTF-8"'):
        r = client.post("/v1/instances", {"env_id": "CartPole-v1"}, headers={"Content-Type": content_type})
        assert r.status == 201, r
        client.created.append(iid := r.json["instance_id"])
        r = client.post(f"/v1/instances/{iid}/reset", {}, headers={"Content-Type": content_type})
        assert r.status == 200, r
    # No body, no Content-Type: a reset; GET and DELETE need none either.
    r = client.post(f"/v1/instances/{cartpole}/reset", headers={"Content-Type": None})
    assert r.status == 200, r
    assert client.get(f"/v1/instances/{cartpole}", headers={"Content-Type": None}).status == 200
    r = client.post(f"/v1/instances/{cartpole}/step", {"action": 0}, headers={"Content-Type": "text/plain"})
    _problem(r, "unsupported_media_type")
    assert client.ok("GET", f"/v1/instances/{cartpole}")["episode_steps"] == 0


@pytest.mark.parametrize(
    "fields, options",
    [
        ({}, {"low": "abc"}),
        ({}, {"low": 0.1, "high": -0.1}),
        ({}, {"high": [1]}),
        ({"num_envs": 2, "vectorization": "sync"}, {"low": "abc"}),
        ({"num_envs": 2, "vectorization": "async"}, {"low": "abc"}),  # its workers live on
    ],
)
def test_bad_reset_options_are_invalid_options_and_the_instance_goes_on(client, fields, options):
    iid = client.create("CartPole-v1", seed=4, **fields)
    single = "num_envs" not in fields
    action = 0 if single else [0, 0]

    def refused():
        body = _problem(client.post(f"/v1/instances/{iid}/reset", {"options": options}), "invalid_options")
        assert (body["field"], body["instance_id"]) == ("options", iid)
        assert "CartPole-v1 rejected the reset options" in body["detail"] and "ValueError" in body["detail"]
        assert client.ok("GET", f"/v1/instances/{iid}")["status"] == "needs_reset"

    refused()
    assert _problem(client.post(f"/v1/instances/{iid}/step", {"action": action}), "not_reset")
    # The creation seed still seeds the first reset that happens.
    first = client.reset(iid)["observation"]
    if single:
        assert first == tensors.encode(gymnasium.make("CartPole-v1").reset(seed=4)[0])
    client.step(iid, action)
    refused()  # mid-episode: that episode is over
    assert _problem(client.post(f"/v1/instances/{iid}/step", {"action": action}), "episode_ended")
    obs = tensors.decode(client.reset(iid, options={"low": -0.01, "high": 0.01})["observation"], "o")
    assert abs(obs).max() <= 0.01
    assert client.step(iid, action)["observation"]
    instance = client.ok("GET", f"/v1/instances/{iid}")
    assert (instance["status"], instance["episode_steps"]) == ("running", 1)


def test_empty_reset_body_is_an_empty_reset(client, cartpole):
    assert client.post(f"/v1/instances/{cartpole}/reset", raw=b"").status == 200


@pytest.mark.parametrize("env_id", ["NoSuchEnv-v0", "test/Hidden-v0", "dm_control/cartpole/nope", "Acrobot-v1"])
def test_unknown_env(client, env_id):
    assert _problem(client.get(env_path(env_id)), "unknown_env")["env_id"] == env_id
    r = client.post("/v1/instances", {"env_id": env_id})
    assert _problem(r, "unknown_env")["env_id"] == env_id


@pytest.mark.parametrize(
    "method, route",
    [
        ("GET", ""),
        ("DELETE", ""),
        ("POST", "/reset"),
        ("POST", "/step"),
        ("GET", "/render"),
        ("GET", "/q_star?gamma=0.5"),
    ],
)
def test_unknown_instance(client, method, route):
    body = {"action": 0} if route == "/step" else {}
    r = client.request(method, f"/v1/instances/0123456789abcdef{route}", body)
    assert _problem(r, "unknown_instance")["instance_id"] == "0123456789abcdef"


def test_not_reset(client):
    iid = client.create("CartPole-v1")
    body = _problem(client.post(f"/v1/instances/{iid}/step", {"action": 0}), "not_reset")
    assert body["instance_id"] == iid
    _problem(client.get(f"/v1/instances/{iid}/render"), "not_reset")
    assert client.ok("GET", f"/v1/instances/{iid}")["status"] == "needs_reset"


@pytest.mark.parametrize(
    "kwargs, field",
    [({"gravity": 3.0}, "gravity"), ({"sutton_barto_reward": "yes"}, "sutton_barto_reward")],
)
def test_invalid_kwargs(client, kwargs, field):
    r = client.post("/v1/instances", {"env_id": "CartPole-v1", "kwargs": kwargs})
    assert _problem(r, "invalid_kwargs")["field"] == f"kwargs.{field}"


def test_invalid_action_over_the_wire_changes_nothing(client, cartpole):
    r = client.post(f"/v1/instances/{cartpole}/step", {"action": 1.0})
    body = _problem(r, "invalid_action")
    assert (body["field"], body["value"], body["reason"]) == ("action", 1.0, "wrong_type")
    assert body["space"] == {"type": "discrete", "n": 2, "start": 0}
    assert client.ok("GET", f"/v1/instances/{cartpole}")["episode_steps"] == 0
    iid = client.create("test/Spaces-v0")
    client.reset(iid)
    action = [2, [0.5, 3.5], [1, 2], [1, 0], {"arm": [1.5], "grip": 1}]
    body = _problem(client.post(f"/v1/instances/{iid}/step", {"action": action}), "invalid_action")
    assert (body["field"], body["value"], body["reason"]) == ("action[1][1]", 3.5, "out_of_bounds")
    action[1], action[4]["grip"] = [0.5, 0.5], False
    body = _problem(client.post(f"/v1/instances/{iid}/step", {"action": action}), "invalid_action")
    assert (body["field"], body["reason"]) == ("action[4].grip", "wrong_type")


def test_pixels_unsupported(client):
    body = {"env_id": "test/Spaces-v0", "observation": {"mode": "pixels"}}
    r = client.post("/v1/instances", body)
    assert _problem(r, "pixels_unsupported")["env_id"] == "test/Spaces-v0"
    iid = client.create("test/Spaces-v0")
    client.reset(iid)
    _problem(client.get(f"/v1/instances/{iid}/render"), "pixels_unsupported")


def test_no_q_star(client, cartpole):
    r = client.get(f"/v1/instances/{cartpole}/q_star?gamma=0.9")
    assert _problem(r, "no_q_star")["env_id"] == "CartPole-v1"


def test_env_error_breaks_only_that_instance(client, cartpole):
    iid = client.create("test/Raising-v0")
    client.reset(iid)
    body = _problem(client.post(f"/v1/instances/{iid}/step", {"action": 1}), "env_error")
    assert body["instance_id"] == iid and "traceback" not in body
    assert "step asked to raise" in body["detail"]
    assert client.ok("GET", f"/v1/instances/{iid}")["status"] == "broken"
    for method, route, payload in [("POST", "reset", {}), ("POST", "step", {"action": 0}), ("GET", "render", None)]:
        r = client.request(method, f"/v1/instances/{iid}/{route}", payload)
        assert _problem(r, "instance_broken")["instance_id"] == iid
    assert client.step(cartpole, 0)["reward"] == 1.0
    assert client.request("DELETE", f"/v1/instances/{iid}").status == 204


def test_a_dead_worker_is_worker_died_and_its_instance_closes(start_server):
    server = start_server()
    c = server.client()
    iid = c.create("CartPole-v1", num_envs=2, vectorization="async")
    other = c.create("CartPole-v1")
    c.reset(iid, seed=1)
    c.reset(other, seed=1)
    # The workers are the forkserver's children: two levels below the server.
    workers = set().union(*(descendants(p) for p in descendants(server.proc.pid)))
    assert len(workers) == 2
    victim = min(workers)
    os.kill(victim, signal.SIGKILL)
    body = _problem(c.post(f"/v1/instances/{iid}/step", {"action": [0, 1]}), "worker_died")
    assert body["instance_id"] == iid and body["worker_pids"] == [victim]
    _problem(c.post(f"/v1/instances/{iid}/step", {"action": [0, 1]}), "instance_broken")
    assert c.step(other, 0)["reward"] == 1.0
    assert c.request("DELETE", f"/v1/instances/{iid}").status == 204
    deadline = time.monotonic() + 10
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in workers), "the surviving worker outlived its instance"
    assert "closing instance" not in "".join(server.stderr)


@pytest.mark.parametrize(
    "method, route, payload",
    [
        ("POST", "reset", {"options": {"raise": True}}),
        ("GET", "render", None),
    ],
)
def test_env_error_in_reset_and_render(client, method, route, payload):
    iid = client.create("test/Raising-v0")
    if route == "render":
        client.reset(iid)
    _problem(client.request(method, f"/v1/instances/{iid}/{route}", payload), "env_error")
    assert client.ok("GET", f"/v1/instances/{iid}")["status"] == "broken"


def test_env_error_while_building(client):
    for r in (
        client.post("/v1/instances", {"env_id": "test/BrokenBuild-v0"}),
        client.get(env_path("test/BrokenBuild-v0")),
    ):
        body = _problem(r, "env_error")
        assert body["env_id"] == "test/BrokenBuild-v0" and "cannot build" in body["detail"]
    assert client.get("/v1/health").status == 200


def test_internal_error_is_caught_and_the_server_stays_up(client):
    iid = client.create("test/Raising-v0")
    r = client.post(f"/v1/instances/{iid}/reset", {"options": {"bad_info": True}})
    assert set(_problem(r, "internal_error")) == {"type", "title", "status", "code", "detail"}
    assert client.get("/v1/health").status == 200


def test_kwargs_the_env_rejects_name_the_kwargs(client):
    r = client.post("/v1/instances", {"env_id": "RobotGridWorld-v0", "kwargs": {"goal": [0, 3]}})
    assert _problem(r, "invalid_kwargs")["field"] == "kwargs"
