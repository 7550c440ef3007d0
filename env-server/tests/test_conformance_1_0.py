"""The conformance suite against server_1_0.py, a small server of protocol 1.0 that takes the
choices the spec leaves open: the suite must pass it wherever it is right, and fail it only
where it breaks the protocol, with a message rather than a traceback."""

from __future__ import annotations

import http.client
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import Server
from env_client.conformance.wire import Wire

SERVER_1_0 = [sys.executable, str(Path(__file__).parent / "server_1_0.py"), "--port", "0"]
BIG = 16 * 2**20  # a body limit past what the sockets buffer: the upload cannot end before the answer


def suite(url: str, *args: str) -> tuple[int, str]:
    result = subprocess.run(
        [sys.executable, "-m", "env_client.conformance", url, *args], capture_output=True, text=True, timeout=300
    )
    return result.returncode, result.stdout + result.stderr


def line_of(output: str, check: str) -> str:
    """The suite's output line of one check."""
    found = [line for line in output.splitlines() if re.match(rf"[A-Z]{{4}}\b.*?  {re.escape(check)}(:|$)", line)]
    assert len(found) == 1, output
    return found[0]


@pytest.fixture
def server_1_0(start_server):
    def start(*flags: str) -> Server:
        return start_server(*flags, command=SERVER_1_0)

    return start


def test_a_413_sent_before_the_body_ends_is_read(server_1_0):
    server = server_1_0("--max-body-bytes", str(BIG))
    body = b"{" + b" " * BIG + b"}"
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    with pytest.raises((BrokenPipeError, ConnectionResetError)):  # what the suite met, and failed on
        conn.request("POST", "/v1/instances", body=body, headers={"Content-Type": "application/json"})
    conn.close()
    answer = Wire(server.url).request("POST", "/v1/instances", raw=body, headers={"Content-Type": "application/json"})
    assert answer.status == 413 and answer.json["code"] == "body_too_large", answer
    code, output = suite(server.url, "--only", "body_too_large")
    assert code == 0 and line_of(output, "body_too_large").startswith("PASS"), output


def test_a_reset_that_leaves_no_answer_is_a_plain_failure(server_1_0):
    server = server_1_0("--oversized", "reset")
    code, output = suite(server.url, "--only", "body_too_large")
    line = line_of(output, "body_too_large")
    assert code == 1 and line.startswith("FAIL"), output
    assert "no answer could be read, the connection broke" in line and "RFC 9112 9.6" in line, output
    assert "(at " not in line, output  # the suite's message, not an exception it did not foresee


def test_problem_members_and_tensor_forms_the_spec_leaves_open(server_1_0):
    server = server_1_0()
    wire = Wire(server.url)
    instance = wire.request("POST", "/v1/instances", {"env_id": "Pendulum-v1", "tensor_encoding": "base64"}).json
    assert "b64" in instance["action_space"]["high"]  # every tensor in the asked form, the bounds too
    wire.request("POST", f"/v1/instances/{instance['instance_id']}/reset", {})
    nan = {"dtype": "float32", "shape": [1], "data": ["nan"]}
    problem = wire.request("POST", f"/v1/instances/{instance['instance_id']}/step", {"action": nan}).json
    assert problem["reason"] == "not_finite" and problem["value"] == nan  # the action, not the element
    problem = wire.request("POST", "/v1/instances", {"env_id": "Pendulum-v1", "colour": 1}).json
    assert problem["code"] == "invalid_request" and "field" not in problem  # optional: "when known"
    wire.close()
    code, output = suite(server.url, "--only", "non-finite", "--only", "space ", "--only", "invalid_action")
    for check in ("non-finite floats", "space box", "space discrete", "invalid_action"):
        assert line_of(output, check).startswith("PASS"), output
    assert code == 0, output
