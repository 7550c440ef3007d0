"""Plain HTTP/1.1 for the checks: every header and byte as sent, nothing retried or hidden."""

from __future__ import annotations

import http.client
import json
import socket
import threading
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import quote, urlsplit


@dataclass
class Answer:
    status: int
    headers: dict[str, str]  # names lower-cased
    raw: bytes
    json: Any = field(default=None)

    def __post_init__(self) -> None:
        try:
            self.json = json.loads(self.raw) if self.raw else None
        except ValueError:
            self.json = None

    def __repr__(self) -> str:
        return f"HTTP {self.status} {self.raw[:300]!r}"


class Wire:
    """One server: a keep-alive connection per thread, the token on every request but when told."""

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"the URL must be http(s)://host[:port][/prefix], not {url!r}")
        self.url = url
        self.scheme = parts.scheme
        self.host = parts.hostname
        self.port = parts.port or (443 if parts.scheme == "https" else 80)
        self.netloc = parts.netloc
        self.prefix = parts.path.rstrip("/")
        self.token = token
        self.timeout = timeout
        self._local = threading.local()

    def connection(self) -> http.client.HTTPConnection:
        cls = http.client.HTTPSConnection if self.scheme == "https" else http.client.HTTPConnection
        return cls(self.host, self.port, timeout=self.timeout)

    def request(
        self,
        method: str,
        path: str,
        body: Any = None,
        *,
        raw: bytes | None = None,
        headers: dict[str, str | None] | None = None,
        token: bool = True,
    ) -> Answer:
        """body is sent as JSON (with its Content-Type); raw as is. A header given as None is left out."""
        sent: dict[str, str | None] = {}
        if token and self.token:
            sent["Authorization"] = f"Bearer {self.token}"
        if body is not None:
            raw = json.dumps(body).encode()
            sent["Content-Type"] = "application/json"
        sent.update(headers or {})
        sent = {k: v for k, v in sent.items() if v is not None}
        for attempt in range(2):
            conn = getattr(self._local, "conn", None)
            if conn is None:
                conn = self._local.conn = self.connection()
            try:
                try:
                    conn.request(method, self.prefix + path, body=raw, headers=sent)
                except (BrokenPipeError, ConnectionResetError):
                    # A server may answer from the head (a 413 for a body over its limit) and
                    # close before the whole body is sent: that answer is still there to read.
                    if conn.sock is None:
                        raise
                response = conn.getresponse()
                data = response.read()
            except (ConnectionError, http.client.RemoteDisconnected, http.client.BadStatusLine):
                conn.close()
                self._local.conn = None
                if attempt:  # a kept-alive connection the server had closed is retried once
                    raise
                continue
            if response.getheader("connection", "").lower() == "close":
                conn.close()
                self._local.conn = None
            return Answer(response.status, {k.lower(): v for k, v in response.getheaders()}, data)
        raise AssertionError("unreachable")

    def pipelined(self, requests: list[tuple[str, str, Any]]) -> list[Answer]:
        """Send every (method, path, json body) on one new connection before reading any answer."""
        out = b""
        for method, path, body in requests:
            data = json.dumps(body).encode()
            head = [
                f"{method} {self.prefix + path} HTTP/1.1",
                f"Host: {self.netloc}",
                "Content-Type: application/json",
                f"Content-Length: {len(data)}",
            ]
            if self.token:
                head.append(f"Authorization: Bearer {self.token}")
            out += ("\r\n".join(head) + "\r\n\r\n").encode() + data
        with socket.create_connection((self.host, self.port), timeout=self.timeout) as sock:
            sock.sendall(out)
            reader = sock.makefile("rb")
            return [_read_answer(reader) for _ in requests]

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None


def _read_answer(reader) -> Answer:
    status_line = reader.readline()
    if not status_line:
        raise ConnectionError("the server closed the connection before answering every request")
    status = int(status_line.split()[1])
    headers: dict[str, str] = {}
    while line := reader.readline().rstrip(b"\r\n"):
        name, _, value = line.decode("latin-1").partition(":")
        headers[name.strip().lower()] = value.strip()
    if "content-length" not in headers:
        raise ConnectionError(f"a pipelined answer without Content-Length: {headers}")
    return Answer(status, headers, reader.read(int(headers["content-length"])))


def env_path(env_id: str) -> str:
    return "/v1/envs/" + quote(env_id, safe="")


def instance_path(instance_id: str, route: str = "") -> str:
    return "/v1/instances/" + quote(instance_id, safe="") + (f"/{route}" if route else "")
