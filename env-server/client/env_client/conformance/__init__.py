"""The protocol's conformance suite: checks a running env-server, over HTTP only, against
protocol/PROTOCOL.md. Documented for implementers in protocol/CONFORMANCE.md.

    python -m env_client.conformance http://127.0.0.1:8000 [--token T] [--env ID ...]
"""

from __future__ import annotations

import traceback
from collections.abc import Iterator
from dataclasses import dataclass

from .checks import CHECKS, Context, Skipped
from .values import Failed
from .wire import Wire

__all__ = ["CHECKS", "Result", "run"]


@dataclass
class Result:
    name: str
    outcome: str  # "pass", "fail" or "skip"
    detail: str


def run(
    url: str,
    token: str | None = None,
    env_ids: list[str] | None = None,
    max_envs: int = 10,
    only: list[str] | None = None,
) -> Iterator[Result]:
    """Run the checks (those whose names contain one of `only`, when given), one Result each."""
    ctx = Context(Wire(url, token), env_ids, max_envs)
    try:
        for name, fn in CHECKS:
            if only and not any(word in name for word in only):
                continue
            try:
                detail = fn(ctx)
                yield Result(name, "pass", detail or "")
            except Skipped as e:
                yield Result(name, "skip", str(e))
            except Failed as e:
                yield Result(name, "fail", str(e))
            except Exception as e:  # noqa: BLE001 - a server's answer the suite did not foresee
                where = traceback.extract_tb(e.__traceback__)[-1]
                yield Result(name, "fail", f"{type(e).__name__}: {e} (at {where.name}:{where.lineno})")
    finally:
        ctx.close()
