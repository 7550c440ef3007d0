"""The conformance suite (python -m env_client.conformance) and schemathesis against every
server under test, each a real process, at the level both report (1.1: every check required);
and the suite against a deliberately broken server, whose breaks it must report.

SERVERS lists the servers under test: a command that serves on a free port and prints
`env-server listening on http://127.0.0.1:PORT`, the flags that give it small limits (so the
suite can reach them), the envs the env checks use, and the checks that may skip there (a
space kind none of its envs has, say). Another implementation joins the tests with one entry.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import urllib3
from conftest import PYTHON_SERVER, RUST_SERVER, Server, conformance, outcomes
from env_client.conformance import CHECKS as SUITE_CHECKS  # test_openapi has a CHECKS of its own

MAX_INSTANCES = 16
MAX_BODY = 65536
IDLE_TIMEOUT_S = 2
TOKEN = "conformance-token"
LIMITS = [
    "--max-instances",
    str(MAX_INSTANCES),
    "--max-body-bytes",
    str(MAX_BODY),
    "--idle-timeout",
    str(IDLE_TIMEOUT_S),
]


@dataclass
class UnderTest:
    command: list[str]
    flags: list[str]  # limits (and what else the server needs) for the suite
    envs: list[str]  # the envs the env checks run on (--env)
    skips: set[str] = field(default_factory=lambda: {"token", "token scheme in any case"})  # checks that may skip
    schemathesis: bool = True  # False where another test runs it (the Python server: test_openapi)
    token_flags: list[str] = field(default_factory=lambda: ["--token", TOKEN])


SERVERS = {
    "python": UnderTest(
        PYTHON_SERVER,
        LIMITS + ["--allow", "test/Spaces-v0"],
        ["CartPole-v1", "Pendulum-v1", "RobotGridWorld-v0", "test/Spaces-v0"],
        schemathesis=False,
    ),
    # env-server-rs serves four native envs: none has a space of these kinds.
    "rust": UnderTest(
        RUST_SERVER,
        LIMITS,
        ["CartPole-v1", "MountainCar-v0", "Pendulum-v1", "RobotGridWorld-v0"],
        skips={
            "token",
            "token scheme in any case",
            "space multi_discrete",
            "space multi_binary",
            "space dict",
            "space tuple",
        },
    ),
}


@pytest.fixture(scope="module", params=sorted(SERVERS))
def under_test(request):
    spec = SERVERS[request.param]
    server = Server(*spec.flags, command=spec.command)
    yield spec, server
    server.stop()


def test_the_suite_passes(under_test):
    spec, server = under_test
    code, output = conformance(server.url, *[a for env_id in spec.envs for a in ("--env", env_id)])
    print(output)
    lines, found = output.splitlines(), outcomes(output)
    assert lines[0] == "level 1.1: the server reports protocol_version '1.1'", output
    assert set(found) == {c.name for c in SUITE_CHECKS}, output  # one line each, with its version
    assert {found[c.name].split()[1] for c in SUITE_CHECKS} == {"(1.0)", "(1.1)"}, output
    failed = [name for name, outcome in found.items() if outcome.startswith(("FAIL", "INFO"))]
    assert code == 0 and not failed, output  # at 1.1 every check is required: none is INFO
    skipped = {name for name, outcome in found.items() if outcome.startswith("SKIP")}
    assert skipped <= spec.skips, output
    assert lines[-2:] == [
        "1.1 is the newest level this suite knows",
        f"conformance at 1.1: {len(SUITE_CHECKS) - len(skipped)} pass, 0 fail, {len(skipped)} skip, 0 info "
        f"against {server.url}",
    ], output


def test_the_token(under_test):
    spec, _ = under_test
    server = Server(*spec.flags, *spec.token_flags, command=spec.command)
    try:
        code, output = conformance(
            server.url, "--token", TOKEN, "--only", "token", "--only", "info", "--only", "health"
        )
        assert code == 0 and outcomes(output) == {
            "health": "PASS (1.0)",
            "info": "PASS (1.0)",
            "token": "PASS (1.0)",
            "token scheme in any case": "PASS (1.1)",
        }, output
        assert "PASS (1.0)  token [why: keeps out whoever reaches the port without the token]" in output
        code, output = conformance(server.url, "--only", "info")  # no token given
        assert code == 1 and outcomes(output) == {"info": "FAIL (1.0)"}, output
    finally:
        server.stop()


# ------------------------------------------------------ a broken server


@pytest.fixture(scope="module")
def broken(server):
    """The session server behind broken_proxy.py, with three breaks."""
    proxy = subprocess.Popen(
        [
            sys.executable,
            str(Path(__file__).parent / "broken_proxy.py"),
            str(server.port),
            "trailing-slash",
            "autoreset",
            "base64",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    line = proxy.stdout.readline().strip()
    assert line.startswith("listening on http://127.0.0.1:"), line
    yield line[len("listening on ") :]
    proxy.terminate()
    proxy.wait(10)


def test_a_broken_server_fails_where_it_is_broken(broken):
    code, output = conformance(
        broken,
        "--env",
        "CartPole-v1",
        "--only",
        "health",
        "--only",
        "not_found",
        "--only",
        "space box",
        "--only",
        "vector",
    )
    assert code == 1, output
    assert outcomes(output) == {
        "health": "PASS (1.0)",  # not broken
        "not_found": "PASS (1.0)",
        "trailing slash not_found": "FAIL (1.1)",  # /v1/info/ answered
        "space box": "FAIL (1.0)",  # tensor_encoding base64 ignored
        "vector autoreset (next-step)": "FAIL (1.0)",  # autoreset flags lost
    }, output
    assert "autoreset is false" in output and "tensor_encoding asked for b64" in output
    assert "conformance at 1.1: 2 pass, 3 fail, 0 skip, 0 info" in output
    # held to 1.0, its trailing slashes are no failure (1.1 added that rule), only information
    code, output = conformance(broken, "--only", "not_found", "--level", "1.0")
    assert code == 0 and outcomes(output) == {"not_found": "PASS (1.0)", "trailing slash not_found": "INFO (1.1)"}
    assert "1.1 adds 1 check: trailing slash not_found (would fail)" in output, output


# ---------------------------------------------------------- schemathesis
# (test_openapi.py runs it on the Python server, with its test envs and pinned instances)

SCHEMATHESIS = [name for name in sorted(SERVERS) if SERVERS[name].schemathesis]


@pytest.fixture(scope="module", params=SCHEMATHESIS)
def generated_against(request):
    spec = SERVERS[request.param]
    server = Server(*spec.flags, command=spec.command)
    yield server.url
    server.stop()


if SCHEMATHESIS:
    from test_openapi import CHECKS, GENERATION, schema

    @GENERATION
    @schema.parametrize()
    def test_generated(case, generated_against):
        response = case.call_and_validate(base_url=generated_against, checks=CHECKS)
        if case.method == "POST" and case.path == "/v1/instances" and response.status_code == 201:
            # deleted at once, so the instance limit is never the cause of an answer
            urllib3.request("DELETE", f"{generated_against}/v1/instances/{response.json()['instance_id']}")
