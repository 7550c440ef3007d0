"""The conformance suite against server_1_0.py, a small server of protocol 1.0 that takes the
choices the spec leaves open: the suite must pass it wherever it is right, and fail it only
where it breaks the protocol, with a message rather than a traceback. At level 1.0 (the
version it reports, or --level 1.0) it passes; held to 1.1 it fails exactly the 1.1 checks of
what it lacks (protocol/CHANGELOG.md)."""

from __future__ import annotations

import http.client
import re
import sys
from pathlib import Path

import pytest
from conftest import Server, conformance, outcomes
from env_client.conformance import CHECKS
from env_client.conformance.wire import Wire

SERVER_1_0 = [sys.executable, str(Path(__file__).parent / "server_1_0.py"), "--port", "0"]
BIG = 16 * 2**20  # a body limit past what the sockets buffer: the upload cannot end before the answer
TOKEN = "t-1.0"
ADDED_IN_1_1 = {c.name for c in CHECKS if c.since == "1.1"}
# What server_1_0.py lacks of 1.1 (its docstring); of the other 1.1 checks, "openapi document"
# skips (optional) and "num_envs over max_num_envs" passes (it answers invalid_request anyway).
LACKS_1_1 = {
    "host_not_allowed",
    "unsupported_media_type",
    "trailing slash not_found",
    "bounds checked before the cast",
    "token scheme in any case",
}
NO_ENV_HAS = {"space multi_discrete", "space multi_binary", "space dict", "space tuple"}


def line_of(output: str, check: str) -> str:
    """The suite's output line of one check."""
    pattern = rf"[A-Z]{{4}} \(\d+\.\d+\)  {re.escape(check)}(:| \[|$)"
    found = [line for line in output.splitlines() if re.match(pattern, line)]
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
    code, output = conformance(server.url, "--only", "body_too_large")
    assert code == 0 and line_of(output, "body_too_large").startswith("PASS"), output


def test_a_reset_that_leaves_no_answer_is_a_plain_failure(server_1_0):
    server = server_1_0("--oversized", "reset")
    code, output = conformance(server.url, "--only", "body_too_large")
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
    code, output = conformance(server.url, "--only", "non-finite", "--only", "space ", "--only", "invalid_action")
    for check in ("non-finite floats", "space box", "space discrete", "invalid_action"):
        assert line_of(output, check).startswith("PASS"), output
    assert code == 0, output


def test_a_1_0_server_passes_at_1_0(server_1_0):
    server = server_1_0("--token", TOKEN)  # reports protocol_version "1.0"
    code, output = conformance(server.url, "--token", TOKEN)
    lines, found = output.splitlines(), outcomes(output)
    assert lines[0] == "level 1.0: the server reports protocol_version '1.0'", output
    assert code == 0 and not [name for name, outcome in found.items() if outcome.startswith("FAIL")], output
    assert {name for name, outcome in found.items() if outcome.startswith("SKIP")} == NO_ENV_HAS, output
    assert {name: outcome for name, outcome in found.items() if outcome.startswith("INFO")} == {
        name: "INFO (1.1)" for name in ADDED_IN_1_1
    }, output  # run, shown, not required
    for name in LACKS_1_1:
        assert "not required at 1.0; would fail: " in line_of(output, name), output
    assert "[why: keeps out web pages that point a name of theirs at it (DNS rebinding)]" in line_of(
        output, "host_not_allowed"
    )
    assert lines[-2].startswith(f"1.1 adds {len(ADDED_IN_1_1)} checks: "), output
    assert lines[-2].count("(would fail)") == len(LACKS_1_1), output
    assert lines[-1].startswith(f"conformance at 1.0: {len(CHECKS) - len(ADDED_IN_1_1) - len(NO_ENV_HAS)} pass, 0 fail")


def test_held_to_1_1_it_fails_the_1_1_checks_of_what_it_lacks(server_1_0):
    server = server_1_0("--token", TOKEN, "--protocol-version", "1.1")  # claims 1.1
    code, output = conformance(server.url, "--token", TOKEN)
    lines, found = output.splitlines(), outcomes(output)
    assert lines[0] == "level 1.1: the server reports protocol_version '1.1'", output
    assert code == 1, output
    assert {name: outcome for name, outcome in found.items() if outcome.startswith("FAIL")} == {
        name: "FAIL (1.1)" for name in LACKS_1_1
    }, output
    assert found["openapi document"] == "SKIP (1.1)" and found["num_envs over max_num_envs"] == "PASS (1.1)"
    assert not [name for name, outcome in found.items() if outcome.startswith("INFO")], output
    # --level 1.0 holds it to 1.0 whatever it reports: what it lacks is information again
    code, output = conformance(
        server.url, "--token", TOKEN, "--level", "1.0", *[a for n in LACKS_1_1 for a in ("--only", n)]
    )
    assert output.splitlines()[0] == "level 1.0: --level 1.0 (the server reports 1.1)", output
    assert code == 0 and outcomes(output) == {name: "INFO (1.1)" for name in LACKS_1_1}, output


@pytest.mark.parametrize(
    ("reported", "level"),
    [("1", "1.0"), ("1.0", "1.0"), ("1.1", "1.1"), ("1.7", "1.1")],
)
def test_the_level_is_the_reported_version(server_1_0, reported, level):
    server = server_1_0("--protocol-version", reported)
    code, output = conformance(server.url, "--only", "info", "--only", "host_not_allowed")
    first = output.splitlines()[0]
    assert first.startswith(f"level {level}: the server reports protocol_version '{reported}'"), output
    assert ("newer than" in first) == (reported == "1.7"), output
    host = "FAIL (1.1)" if level == "1.1" else "INFO (1.1)"
    assert outcomes(output) == {"info": "PASS (1.0)", "host_not_allowed": host}, output
    assert code == (1 if level == "1.1" else 0), output


def test_another_major_version_fails_the_info_check(server_1_0):
    server = server_1_0("--protocol-version", "2.0")
    code, output = conformance(server.url, "--only", "info")
    assert output.splitlines()[0].startswith("level 1.1: the server reports no 1.x protocol_version"), output
    assert code == 1 and "protocol_version '2.0' is not 1 or 1.x" in line_of(output, "info"), output


def test_the_changelog_names_every_1_1_check():
    text = (Path(__file__).resolve().parents[2] / "protocol" / "CHANGELOG.md").read_text()
    section = text[text.index("## 1.1") : text.index("## 1.0")]
    named = set(re.findall(r"\| `([^`]+)`[^|]*\|\n", section))  # the tables' check column
    assert ADDED_IN_1_1 <= named <= {c.name for c in CHECKS}, named
