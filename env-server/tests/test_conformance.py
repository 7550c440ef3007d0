"""The conformance suite (python -m env_client.conformance) and schemathesis against every
server under test, each a real process; and the suite against a deliberately broken server,
whose breaks it must report.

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
from conftest import PYTHON_SERVER, RUST_SERVER, Server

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
    skips: set[str] = field(default_factory=lambda: {"token"})  # checks that may skip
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
        skips={"token", "space multi_discrete", "space multi_binary", "space dict", "space tuple"},
    ),
}


def conformance(url: str, *args: str) -> tuple[int, str]:
    result = subprocess.run(
        [sys.executable, "-m", "env_client.conformance", url, *args], capture_output=True, text=True, timeout=300
    )
    return result.returncode, result.stdout + result.stderr


def outcomes(output: str) -> dict[str, str]:
    """check name -> PASS, FAIL or SKIP, from the suite's lines."""
    found = {}
    for line in output.splitlines():
        word, _, rest = line.partition("  ")
        if word.strip() in ("PASS", "FAIL", "SKIP"):
            found[rest.split(":")[0]] = word.strip()
    return found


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
    failed = [name for name, outcome in outcomes(output).items() if outcome == "FAIL"]
    assert code == 0 and not failed, output
    skipped = {name for name, outcome in outcomes(output).items() if outcome == "SKIP"}
    assert skipped <= spec.skips, output
    assert "conformance: " in output.splitlines()[-1]


def test_the_token(under_test):
    spec, _ = under_test
    server = Server(*spec.flags, *spec.token_flags, command=spec.command)
    try:
        code, output = conformance(
            server.url, "--token", TOKEN, "--only", "token", "--only", "info", "--only", "health"
        )
        assert code == 0 and outcomes(output) == {"health": "PASS", "info": "PASS", "token": "PASS"}, output
        code, output = conformance(server.url, "--only", "info")  # no token given
        assert code == 1 and outcomes(output) == {"info": "FAIL"}, output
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
        "health": "PASS",  # not broken
        "not_found": "FAIL",  # /v1/info/ answered
        "space box": "FAIL",  # tensor_encoding base64 ignored
        "vector autoreset (next-step)": "FAIL",  # autoreset flags lost
    }, output
    assert "autoreset is false" in output and "tensor_encoding asked for b64" in output
    assert "conformance: 1 pass, 3 fail, 0 skip" in output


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
