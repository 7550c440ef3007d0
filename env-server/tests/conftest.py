"""Real servers for the tests: `python -m env_server serve --port 0` subprocesses."""

from __future__ import annotations

import http.client
import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import quote

import pytest
from env_client.conformance import CHECKS

PLUGINS_DIR = Path(__file__).parent / "plugins"
sys.path.insert(0, str(PLUGINS_DIR))  # the tests build the plugin envs locally too
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from procs import descendants, python_server  # noqa: E402, F401  (descendants: re-exported to the tests)

TEST_ENVS = ["test/Raising-v0", "test/Spaces-v0", "test/Slow-v0", "test/BrokenBuild-v0"]


class Response:
    def __init__(self, status: int, headers: dict[str, str], raw: bytes) -> None:
        self.status = status
        self.headers = headers
        self.raw = raw
        self.json = json.loads(raw) if raw else None

    def __repr__(self) -> str:
        return f"<Response {self.status} {self.raw[:300]!r}>"


class Client:
    """One keep-alive HTTP connection; use one per thread. close() deletes what create() made."""

    def __init__(self, port: int, token: str | None = None) -> None:
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        self.token = token
        self.created: list[str] = []

    def request(
        self,
        method: str,
        path: str,
        body=None,
        *,
        raw: bytes | None = None,
        headers: dict[str, str | None] | None = None,
    ) -> Response:
        """headers add to or replace the defaults; a None value leaves that header out."""
        all_headers = {"Content-Type": "application/json"}
        if self.token:
            all_headers["Authorization"] = f"Bearer {self.token}"
        all_headers.update(headers or {})
        all_headers = {name: value for name, value in all_headers.items() if value is not None}
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        self.conn.request(method, path, body=data, headers=all_headers)
        r = self.conn.getresponse()
        return Response(r.status, {k.lower(): v for k, v in r.getheaders()}, r.read())

    def get(self, path: str, **kw) -> Response:
        return self.request("GET", path, **kw)

    def post(self, path: str, body=None, **kw) -> Response:
        return self.request("POST", path, body, **kw)

    def ok(self, method: str, path: str, body=None, status: int = 200):
        r = self.request(method, path, body)
        assert r.status == status, r
        return r.json

    def create(self, env_id: str = "CartPole-v1", **fields) -> str:
        iid = self.ok("POST", "/v1/instances", {"env_id": env_id, **fields}, 201)["instance_id"]
        self.created.append(iid)
        return iid

    def reset(self, iid: str, **fields) -> dict:
        return self.ok("POST", f"/v1/instances/{iid}/reset", fields)

    def step(self, iid: str, action) -> dict:
        return self.ok("POST", f"/v1/instances/{iid}/step", {"action": action})

    def close(self) -> None:
        for iid in self.created:
            self.request("DELETE", f"/v1/instances/{iid}")
        self.conn.close()


def conformance(url: str, *args: str) -> tuple[int, str]:
    """`python -m env_client.conformance URL ARGS...`: its exit code and output."""
    result = subprocess.run(
        [sys.executable, "-m", "env_client.conformance", url, *args], capture_output=True, text=True, timeout=300
    )
    return result.returncode, result.stdout + result.stderr


def outcomes(output: str) -> dict[str, str]:
    """check name -> its outcome and the version that requires it ("PASS (1.0)", "INFO (1.1)"),
    from the suite's lines."""
    names = sorted((c.name for c in CHECKS), key=len, reverse=True)  # the longest name that fits
    found = {}
    for line in output.splitlines():
        head = re.match(r"(PASS|FAIL|SKIP|INFO) \((\d+\.\d+)\)  ", line)
        if head:
            rest = line[head.end() :]
            name = next(n for n in names if rest == n or rest.startswith((f"{n}:", f"{n} [")))
            found[name] = f"{head[1]} ({head[2]})"
    return found


def env_path(env_id: str) -> str:
    return "/v1/envs/" + quote(env_id, safe="")


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


PYTHON_SERVER = python_server("warning")
# The Rust server (env-server-rs/src/main.rs), which the Makefile builds before pytest.
RUST_SERVER_BIN = Path(
    os.environ.get("ENV_SERVER_RS") or Path(__file__).resolve().parents[2] / "target" / "release" / "env-server-rs"
)
RUST_SERVER = [str(RUST_SERVER_BIN), "serve", "--port", "0", "--exit-with-parent", "--log-level", "warning"]


class Server:
    """A server process on a free port: the Python one with args added, or any command that
    prints the same readiness line (`env-server listening on http://127.0.0.1:PORT`)."""

    def __init__(self, *args: str, env: dict[str, str] | None = None, command: list[str] | None = None) -> None:
        full_env = dict(os.environ)
        full_env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PLUGINS_DIR), full_env.get("PYTHONPATH")]))
        full_env["ENV_SERVER_PLUGINS"] = "plugin_envs"
        full_env.pop("ENV_SERVER_TOKEN", None)
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [*(command or PYTHON_SERVER), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=full_env,
        )
        self.stderr: list[str] = []
        line = self._readiness_line()
        prefix = "env-server listening on http://127.0.0.1:"
        if not line.startswith(prefix):
            self.stop()
            raise RuntimeError(f"no readiness line, got {line!r}; stderr:\n{''.join(self.stderr)}")
        self.port = int(line[len(prefix) :])
        threading.Thread(target=self._drain, daemon=True).start()

    def _readiness_line(self) -> str:
        result: list[str] = []
        reader = threading.Thread(target=lambda: result.append(self.proc.stdout.readline()))
        reader.start()
        reader.join(60)
        if not result:
            self.stop()
            raise RuntimeError("the server printed nothing within 60 s")
        if not result[0]:
            self.stderr.append(self.proc.stderr.read())
        return result[0].strip()

    def _drain(self) -> None:
        for line in self.proc.stderr:
            self.stderr.append(line)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def client(self, token: str | None = None) -> Client:
        return Client(self.port, token)

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture(scope="session")
def server():
    s = Server(*[a for env_id in TEST_ENVS for a in ("--allow", env_id)])
    yield s
    s.stop()


@pytest.fixture
def client(server):
    c = server.client()
    yield c
    c.close()


@pytest.fixture
def make_client(server):
    """More clients of the session server (one per thread); closed at teardown."""
    made: list[Client] = []

    def make() -> Client:
        made.append(server.client())
        return made[-1]

    yield make
    for c in made:
        c.close()


@pytest.fixture
def start_server():
    """Start extra short-lived servers with options; all are stopped at teardown."""
    started: list[Server] = []

    def start(*args: str, env: dict[str, str] | None = None, command: list[str] | None = None) -> Server:
        s = Server(*args, env=env, command=command)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()
