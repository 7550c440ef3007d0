"""Protocol versions (protocol/CHANGELOG.md): both servers report 1.1, the OpenAPI document says
the same, and the Python client takes a server of any 1.x, refusing another major version."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import env_client
import env_server
import pytest
import yaml
from env_client import IncompatibleServer, Session, same_major

PROTOCOL = Path(__file__).resolve().parents[2] / "protocol"


def test_the_python_server_client_and_document_say_1_1():
    assert env_server.PROTOCOL_VERSION == env_client.PROTOCOL_VERSION == "1.1"
    document = yaml.safe_load((PROTOCOL / "openapi.yaml").read_text())
    assert document["info"]["version"] == "1.1"
    assert "## 1.1" in (PROTOCOL / "CHANGELOG.md").read_text()


@pytest.mark.parametrize("theirs", ["1", "1.0", "1.1", "1.7"])
def test_same_major_takes_every_1_x(theirs):
    assert same_major(theirs, env_client.PROTOCOL_VERSION)


@pytest.mark.parametrize("theirs", ["2", "2.0", "", "11"])
def test_same_major_refuses_other_majors(theirs):
    assert not same_major(theirs, env_client.PROTOCOL_VERSION)


@pytest.fixture
def info_server():
    """A server whose GET /v1/info reports the protocol_version set in `reported[0]`."""
    reported = ["1"]

    class Info(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = json.dumps({"protocol_version": reported[0], "server_version": "0"}).encode()
            self.send_response(200 if self.path == "/v1/info" else 404)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Info)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", reported
    server.shutdown()
    server.server_close()


@pytest.mark.parametrize("theirs", ["1", "1.0", "1.1", "1.7"])
def test_the_client_takes_a_server_of_1_x(info_server, theirs):
    url, reported = info_server
    reported[0] = theirs
    session = Session(url)
    try:
        assert session.server_info()["protocol_version"] == theirs
    finally:
        session.close()


@pytest.mark.parametrize("theirs", ["2", "2.0", ""])
def test_the_client_refuses_another_major_version(info_server, theirs):
    url, reported = info_server
    reported[0] = theirs
    session = Session(url)
    try:
        with pytest.raises(IncompatibleServer, match=f"protocol version '{theirs}', this client 1.1"):
            session.server_info()
    finally:
        session.close()
