"""Adaptive busy-poll for uvicorn's httptools protocol (`serve --busy-poll`).

On a VM whose idle vCPUs halt, a request that finds the server's CPU halted pays a
host wake-up first (tens of µs; docs/BENCHMARKS.md, row *floor*). A learner stepping a
light env in a loop sends its next request a few tens of µs after the response, so
after each response the server polls its sockets for a short window before it lets
the event loop sleep. It only spins while requests keep coming inside the window: once
one has not, it sleeps until one does, so a learner that pauses between steps (updates,
evaluation) costs no spinning.

The spin never delays other work: it runs only when no other request is in flight,
it watches every connection and the listening socket, stopping when any is ready,
and it yields the CPU at every turn to any other process that wants it.
"""

from __future__ import annotations

import os
import select
import time

from .http_protocol import ProblemProtocol

# 250 µs: on the 2-vCPU VM of docs/BENCHMARKS.md the benchmark's step p50 was 156 µs
# with 100 µs (some requests missed), 141 with 250 and 141 with 500 (no better, and a
# wider window spins longer for nothing when the request does not come).
DEFAULT_WINDOW_S = 250e-6
MAX_CONNECTIONS = 16  # more open connections than this: no spinning (rarely idle anyway)


class _State:
    """Shared by all connections of one server."""

    def __init__(self, window_s: float, listen_fd: int) -> None:
        self.window_s = window_s
        self.listen_fd = listen_fd
        self.spin = True  # spin after the next response?
        self.idle_since = 0.0  # when the last response left with nothing else in flight

    def request_arrived(self) -> None:
        if self.idle_since:
            # Spin next time only if this request came inside the window.
            self.spin = time.perf_counter() - self.idle_since < self.window_s
            self.idle_since = 0.0

    def responded(self, protocol: BusyPollProtocol) -> None:
        # The current task is still in `tasks`; any other one is work in flight.
        if len(protocol.tasks) > 1 or protocol.pipeline:
            return
        self.idle_since = time.perf_counter()
        if self.spin:
            self.spin = self._poll(protocol.connections)

    def _poll(self, connections) -> bool:
        """Spin until a socket is readable (True) or the window ends (False)."""
        if len(connections) > MAX_CONNECTIONS:
            return True
        poller = select.poll()
        for conn in connections:
            fd = getattr(conn, "fd", -1)
            if fd >= 0:
                poller.register(fd, select.POLLIN)
        if self.listen_fd >= 0:
            poller.register(self.listen_fd, select.POLLIN)
        poll, clock = poller.poll, time.perf_counter
        end = clock() + self.window_s
        while not poll(0):
            if clock() > end:
                return False
            os.sched_yield()  # a process waiting for this CPU (the learner?) goes first
        return True


class BusyPollProtocol(ProblemProtocol):
    state: _State  # set by protocol_class()

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        sock = transport.get_extra_info("socket")
        self.fd = sock.fileno() if sock is not None else -1

    def connection_lost(self, exc) -> None:
        self.fd = -1
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self.state.request_arrived()
        super().data_received(data)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self.state.responded(self)


def protocol_class(window_s: float, listen_fd: int = -1) -> type[ProblemProtocol]:
    """The server's httptools protocol, spinning up to `window_s` after a response; 0: none."""
    if window_s <= 0:
        return ProblemProtocol
    return type("BusyPollProtocol", (BusyPollProtocol,), {"state": _State(window_s, listen_fd)})
