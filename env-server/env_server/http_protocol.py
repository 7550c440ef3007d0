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
import math
import sys

import httptools
import orjson
from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol

from . import errors

PROBLEM = b"application/problem+json"
MAX_HEAD_BYTES = 64 * 1024  # request line and headers; llhttp itself has no cap
LINGER_S = 1.0  # after an answer of our own, input is read and dropped this long
HEAD, BODY = "head", "body"  # what a connection waits for while a read deadline runs
log = logging.getLogger("env_server")


class ProblemProtocol(HttpToolsProtocol):
    # Set on a subclass by configured().
    header_timeout_s = 0.0
    body_timeout_s = 0.0
    max_connections = 0

    def connection_made(self, transport) -> None:
        self._timer = None
        self._alarm_at = math.inf  # when _timer fires
        self._waiting = None  # HEAD or BODY while its deadline runs
        self._deadline = 0.0
        self._head_bytes = 0
        self._discard = False
        super().connection_made(transport)
        if self.max_connections and len(self.connections) > self.max_connections:
            # Closed at once, no lingering: under a flood, descriptors are what is short.
            self._answer(
                errors.TooManyConnections(
                    f"the server has {self.max_connections} connections open; try again later",
                    limit=self.max_connections,
                ),
                linger=False,
            )
            return
        self._expect(HEAD, self.header_timeout_s)

    def connection_lost(self, exc) -> None:
        self._stop_timer()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if not self._discard:
            super().data_received(data)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._head_bytes = 0
        if self._waiting != HEAD:  # the first head's deadline runs from the connection
            self._expect(HEAD, self.header_timeout_s)

    def on_url(self, url: bytes) -> None:
        self._count_head(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._count_head(len(name) + len(value))
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        self._expect(BODY, self.body_timeout_s)

    def on_message_complete(self) -> None:
        self._waiting = None
        super().on_message_complete()

    def _count_head(self, size: int) -> None:
        self._head_bytes += size
        if self._head_bytes > MAX_HEAD_BYTES:  # raised through httptools: send_400_response
            raise ValueError(f"its head is over {MAX_HEAD_BYTES} bytes")

    # One timer per connection, moved lazily: a request only stores its deadline, and a
    # timer that fires before the deadline sleeps again until it. A call_later and a cancel
    # for each head and each body cost a request 1 us, 8% of the protocol's own work; this
    # costs what no deadlines at all do (docs/BENCHMARKS.md, step-cpu). A periodic sweep
    # over the connections would cost a request no less, a stored deadline too, and would
    # answer up to a sweep late; this timer fires on the deadline.
    def _expect(self, what: str, timeout: float) -> None:
        if timeout <= 0:
            self._waiting = None
            return
        self._waiting = what
        self._deadline = self.loop.time() + timeout
        if self._deadline < self._alarm_at:  # only a sooner deadline moves the timer
            self._stop_timer()
            self._start_timer()

    def _start_timer(self) -> None:
        self._alarm_at = self._deadline
        self._timer = self.loop.call_at(self._deadline, self._alarm)

    def _stop_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._alarm_at = math.inf

    def _alarm(self) -> None:
        set_for = self._alarm_at
        self._timer = None
        self._alarm_at = math.inf
        if self._waiting is None:
            return  # between requests: the next head starts the timer again
        if self._deadline > set_for:
            self._start_timer()
        elif self._waiting == HEAD:
            self._answer(errors.RequestTimeout(f"no whole request head within {self.header_timeout_s:g} s"))
        else:
            self._body_timed_out()

    def _body_timed_out(self) -> None:
        cycle = self.cycle
        if cycle is not None and not cycle.response_complete:
            # The app is waiting for the body: it reads a disconnect and answers nothing.
            cycle.disconnected = True
            cycle.message_event.set()
            if cycle.response_started:
                self.transport.close()
                return
        self._answer(errors.RequestTimeout(f"the request body did not arrive within {self.body_timeout_s:g} s"))

    def send_400_response(self, msg: str) -> None:
        # uvicorn calls this inside its `except httptools.HttpParserError`: the parser's own
        # message (e.g. "Invalid header value char") says what was wrong.
        error = sys.exc_info()[1]
        if isinstance(error, httptools.HttpParserCallbackError) and error.__context__:
            error = error.__context__  # one of ours, e.g. _count_head's
        reason = f": {error}" if str(error) and isinstance(error, (httptools.HttpParserError, ValueError)) else ""
        self._answer(errors.InvalidRequest(f"the request is not valid HTTP/1.1{reason}"))

    def _answer(self, problem: errors.Problem, linger: bool = True) -> None:
        """Answer a problem outside any request cycle, and close the connection."""
        self._stop_timer()
        if self.transport.is_closing():
            return
        body = orjson.dumps(problem.body())
        head = [STATUS_LINE[problem.status]]
        for name, value in self.server_state.default_headers:
            head += [name, b": ", value, b"\r\n"]
        head += [
            b"content-type: ",
            PROBLEM,
            b"\r\n",
            b"content-length: ",
            str(len(body)).encode(),
            b"\r\n",
            b"connection: close\r\n\r\n",
        ]
        self.transport.write(b"".join(head) + body)
        if not linger:
            self.transport.close()
            return
        # Closing with unread input would reset the connection, and the client could
        # lose the answer: send FIN, and drop what still comes for a moment.
        self._discard = True
        if self.transport.can_write_eof():
            self.transport.write_eof()
        self.loop.call_later(LINGER_S, self.transport.close)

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


def configured(base: type[ProblemProtocol], config) -> type[ProblemProtocol]:
    """base with the server's read timeouts and connection cap."""
    return type(
        base.__name__,
        (base,),
        {
            "header_timeout_s": config.header_timeout_s,
            "body_timeout_s": config.body_timeout_s,
            "max_connections": config.max_connections,
        },
    )
