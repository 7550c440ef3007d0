"""A deliberately broken server for test_conformance.py: a proxy in front of a real one that
breaks the protocol in the ways named on its command line.

    python broken_proxy.py UPSTREAM_PORT BREAK [BREAK ...]   ->  prints "listening on http://127.0.0.1:PORT"

trailing-slash  answers /v1/info/ (and every path with a trailing slash) as the path without it
autoreset       reports every vector copy's autoreset flag as false
base64          ignores tensor_encoding "base64" (creates the instance with "json")
"""

from __future__ import annotations

import http.client
import json
import sys
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

BREAKS = ("trailing-slash", "autoreset", "base64")


def handler(upstream_port: int, breaks: set[str]):
    class Proxy(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive and pipelining, as the server behind it

        def _forward(self) -> None:
            path = self.path
            if "trailing-slash" in breaks and path.endswith("/") and len(path) > 1:
                path = path.rstrip("/")
            length = int(self.headers.get("Content-Length") or 0)
            body = self.rfile.read(length) if length else None
            if "base64" in breaks and body and self.command == "POST" and path == "/v1/instances":
                try:
                    fields = json.loads(body)
                    if fields.get("tensor_encoding") == "base64":
                        body = json.dumps({**fields, "tensor_encoding": "json"}).encode()
                except ValueError:
                    pass
            headers = {k: v for k, v in self.headers.items() if k.lower() != "content-length"}
            if body is not None:
                headers["Content-Length"] = str(len(body))
            conn = http.client.HTTPConnection("127.0.0.1", upstream_port, timeout=60)
            try:
                conn.request(self.command, path, body=body, headers=headers)
                response = conn.getresponse()
                data = response.read()
            finally:
                conn.close()
            if "autoreset" in breaks and path.endswith("/step") and response.status == 200:
                result = json.loads(data)
                if "autoreset" in result:
                    result["autoreset"] = [False] * len(result["autoreset"])
                    data = json.dumps(result).encode()
            self.send_response(response.status)
            for name, value in response.getheaders():
                if name.lower() not in ("content-length", "connection", "date", "server"):
                    self.send_header(name, value)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        do_GET = do_POST = do_PUT = do_DELETE = do_PATCH = _forward

        def log_message(self, *args) -> None:
            pass

    return Proxy


def main() -> None:
    upstream, breaks = int(sys.argv[1]), set(sys.argv[2:])
    unknown = breaks - set(BREAKS)
    if unknown:
        sys.exit(f"unknown breaks {sorted(unknown)}; known: {', '.join(BREAKS)}")
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler(upstream, breaks))
    print(f"listening on http://127.0.0.1:{server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
