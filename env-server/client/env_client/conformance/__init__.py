"""The protocol's conformance suite: checks a running env-server, over HTTP only, against
protocol/PROTOCOL.md. Documented for implementers in protocol/CONFORMANCE.md.

    python -m env_client.conformance http://127.0.0.1:8000 [--token T] [--env ID ...] [--level 1.0]

Each check is required from the protocol version that added what it asks for (LEVELS,
protocol/CHANGELOG.md). A server is checked at the level its protocol_version names, or at the
level given: a check required only above it still runs, as information ("info"), not a failure.
"""

from __future__ import annotations

import traceback
from collections.abc import Iterator
from dataclasses import dataclass

from .checks import CHECKS, LEVELS, Check, Context, Skipped, level_key, level_of
from .values import Failed
from .wire import Wire

__all__ = ["CHECKS", "LEVELS", "Result", "Suite", "run"]


@dataclass
class Result:
    name: str
    outcome: str  # "pass", "fail" or "skip"; "info" for a check required only above the level
    detail: str
    since: str  # the protocol version that requires the check
    why: str | None = None  # a security check: what it keeps out
    as_required: str = ""  # the outcome it would have if it were required ("pass", "fail", "skip")


class Suite:
    """The checks against one server, at one level: `level` (one of LEVELS) if given, else the
    server's protocol_version; `level_reason` says which."""

    def __init__(
        self,
        url: str,
        token: str | None = None,
        env_ids: list[str] | None = None,
        max_envs: int = 10,
        only: list[str] | None = None,
        level: str | None = None,
    ) -> None:
        if level is not None and level not in LEVELS:
            raise ValueError(f"level {level!r}: the suite knows {', '.join(LEVELS)}")
        self.ctx = Context(Wire(url, token), env_ids, max_envs)
        self.checks = [c for c in CHECKS if not only or any(word in c.name for word in only)]
        reported = self._reported()
        if level is not None:
            self.level, self.level_reason = level, f"--level {level} (the server reports {reported})"
        elif level_of(reported) is not None:
            self.level = level_of(reported)
            newer = level_key(reported) > level_key(LEVELS[-1])
            newer = f", newer than the suite's newest level {LEVELS[-1]}" if newer else ""
            self.level_reason = f"the server reports protocol_version {reported!r}{newer}"
        else:
            self.level = LEVELS[-1]
            self.level_reason = f"the server reports no 1.x protocol_version ({reported}): the newest level"

    def _reported(self):
        try:
            return self.ctx.info["protocol_version"]
        except Exception as e:  # noqa: BLE001 - the info check says what is wrong
            return f"none: GET /v1/info: {type(e).__name__}: {e}"[:200]

    def required_at(self, version: str) -> bool:
        """Whether what `version` added is required at the suite's level."""
        return level_key(version) <= level_key(self.level)

    def results(self) -> Iterator[Result]:
        """Run the checks, one Result each; the instances they made are deleted at the end."""
        try:
            for check in self.checks:
                outcome, detail = _attempt(check, self.ctx)
                result = Result(check.name, outcome, detail, check.since, check.why, outcome)
                if not self.required_at(check.since):
                    verdict = {"pass": "passes", "skip": "skips"}.get(outcome, "would fail")
                    result.outcome = "info"
                    result.detail = f"not required at {self.level}; {verdict}" + (f": {detail}" if detail else "")
                yield result
        finally:
            self.ctx.close()


def _attempt(check: Check, ctx: Context) -> tuple[str, str]:
    try:
        return "pass", check.fn(ctx) or ""
    except Skipped as e:
        return "skip", str(e)
    except Failed as e:
        return "fail", str(e)
    except Exception as e:  # noqa: BLE001 - a server's answer the suite did not foresee
        where = traceback.extract_tb(e.__traceback__)[-1]
        return "fail", f"{type(e).__name__}: {e} (at {where.name}:{where.lineno})"


def run(
    url: str,
    token: str | None = None,
    env_ids: list[str] | None = None,
    max_envs: int = 10,
    only: list[str] | None = None,
    level: str | None = None,
) -> Iterator[Result]:
    """Run the checks (those whose names contain one of `only`, when given), one Result each."""
    yield from Suite(url, token, env_ids, max_envs, only, level).results()
