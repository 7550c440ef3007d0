"""uvicorn's httptools protocol with the answers it makes itself in problem+json.

uvicorn answers a request that httptools cannot parse (a malformed request line
or header, conflicting Content-Length / Transfer-Encoding, bad chunked framing,
a path that is not ASCII) with its own text/plain 400, before the app sees a
request. Here that answer is an `invalid_request` problem like the app's.

What stays uvicorn's own: its text/plain 500 when an app raises out of its
call or returns without answering (App answers every Exception of a request
with internal_error, so only a BaseException, an interrupt or a cancellation
at shutdown, gets there; the request cycle that writes that 500 is built
inside uvicorn's on_headers_complete, with no hook to replace it), and its
503 for --limit-concurrency (not used). A connection that closes or times out
before a whole request head has arrived gets no answer at all.
"""

from __future__ import annotations

import logging
import sys

import httptools
import orjson
from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol

from . import errors

PROBLEM = b"application/problem+json"
log = logging.getLogger("env_server")


class ProblemProtocol(HttpToolsProtocol):
    def send_400_response(self, msg: str) -> None:
        # uvicorn calls this inside its `except httptools.HttpParserError`: the parser's own
        # message (e.g. "Invalid header value char") says what was wrong.
        error = sys.exc_info()[1]
        reason = f": {error}" if isinstance(error, httptools.HttpParserError) and str(error) else ""
        problem = errors.InvalidRequest(f"the request is not valid HTTP/1.1{reason}")
        body = orjson.dumps(problem.body())
        head = [STATUS_LINE[400]]
        for name, value in self.server_state.default_headers:
            head += [name, b": ", value, b"\r\n"]
        head += [b"content-type: ", PROBLEM, b"\r\n",
                 b"content-length: ", str(len(body)).encode(), b"\r\n",
                 b"connection: close\r\n\r\n"]
        self.transport.write(b"".join(head) + body)
        self.transport.close()

    def _unsupported_upgrade_warning(self) -> None:
        # The server runs with ws="none": it answers an Upgrade request as plain HTTP
        # (RFC 9110, 7.8), where uvicorn would warn that no WebSocket library is
        # installed. httptools parses nothing more on this connection: close it after
        # the answer instead of leaving it open until the keep-alive timeout.
        log.debug("answered an Upgrade request as plain HTTP")
        if self.cycle is not None and not self.cycle.response_complete:
            self.cycle.keep_alive = False
        else:
            self.transport.close()
