"""Where env calls run: off the event loop, at most `threads` at once, each with a deadline.

Each instance has a lane, a thread of its own that all its calls (its build included)
run on: MuJoCo's and dm_control's GL contexts belong to the thread that made them. A
call takes one of the pool's slots while it runs; Q* may hold at most half of them, so
heavy Q* calls cannot hold up steps. A call past its deadline gives its slot back;
its thread may stay in it (a stopped worker's pipe, a hung env), but only its own
instance waits behind it, and that instance is broken.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import functools
import threading
from collections.abc import Callable
from typing import Any


class CallTimedOut(Exception):
    """The call did not return within its deadline; its thread may still be in it."""


class EnvPool:
    def __init__(self, threads: int, timeout_s: float) -> None:
        self.threads = threads
        self.timeout_s = timeout_s
        self._slots = asyncio.Semaphore(threads)
        self._q_star_slots = asyncio.Semaphore(max(1, threads // 2))
        self.running = 0  # calls in a thread now, timed-out ones still in theirs too
        self._count = threading.Lock()

    def lane(self) -> Lane:
        return Lane(self)

    def _call(self, late: list, on_late, fn, args):
        with self._count:
            self.running += 1
        try:
            result = fn(*args)
        finally:
            with self._count:
                self.running -= 1
        if late and on_late is not None:
            on_late(result)
        return result


class Lane:
    """One instance's thread."""

    def __init__(self, pool: EnvPool) -> None:
        self.pool = pool
        self._executor = concurrent.futures.ThreadPoolExecutor(1, "env-call")
        self.in_call = False  # its thread is inside a call now

    async def run(self, fn: Callable[..., Any], *args: Any, on_late: Callable[[Any], None] | None = None) -> Any:
        """fn(*args) on this lane; CallTimedOut after the pool's timeout_s. A result that
        comes after that goes to on_late, on this lane (e.g. to close an env built late)."""
        async with self.pool._slots:
            return await self._run(fn, args, on_late)

    async def run_q_star(self, fn: Callable[..., Any], *args: Any) -> Any:
        async with self.pool._q_star_slots, self.pool._slots:
            return await self._run(fn, args, None)

    async def _run(self, fn, args, on_late):
        late: list[bool] = []  # not empty once the caller stopped waiting
        call = functools.partial(self._call, late, on_late, fn, args)
        future = asyncio.get_running_loop().run_in_executor(self._executor, call)
        try:
            return await asyncio.wait_for(asyncio.shield(future), self.pool.timeout_s or None)
        except TimeoutError:
            late.append(True)
            raise CallTimedOut(f"no answer within {self.pool.timeout_s:g} s") from None

    def _call(self, *args):
        self.in_call = True
        try:
            return self.pool._call(*args)
        finally:
            self.in_call = False

    def close(self) -> None:
        """No more calls; the thread ends once it is out of its last one."""
        self._executor.shutdown(wait=False, cancel_futures=True)
