"""`python -m env_client.conformance URL`: the level checked, one line per check (with the
version that requires it), what the next level adds, a summary; exit 1 on a failure."""

from __future__ import annotations

import argparse
import os
import sys

from . import LEVELS, Suite

TOKEN_VAR = "ENV_SERVER_TOKEN"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m env_client.conformance",
        description="Check a running env-server against protocol/PROTOCOL.md, over HTTP only. "
        "It creates, steps and deletes instances: point it at a server of its own.",
    )
    parser.add_argument("url", help="the server, http(s)://host:port[/prefix]")
    parser.add_argument(
        "--token",
        default=os.environ.get(TOKEN_VAR) or None,
        help=f"bearer token of a server that needs one (default: ${TOKEN_VAR})",
    )
    parser.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="ENV_ID",
        help="an env to run the env checks on (repeatable); default: the first --max-envs the server lists",
    )
    parser.add_argument(
        "--max-envs",
        type=int,
        default=10,
        metavar="N",
        help="without --env, how many listed envs to read the specs of and use (default: %(default)s)",
    )
    parser.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="WORD",
        help="run only the checks whose names contain WORD (repeatable)",
    )
    parser.add_argument(
        "--level",
        choices=LEVELS,
        help="the protocol version to hold the server to (default: the protocol_version it reports); "
        "checks of later versions are shown as INFO, not failures",
    )
    args = parser.parse_args(argv)
    suite = Suite(args.url, args.token, args.env or None, args.max_envs, args.only, args.level)
    print(f"level {suite.level}: {suite.level_reason}", flush=True)
    counts = {"pass": 0, "fail": 0, "skip": 0, "info": 0}
    above: dict[str, list[str]] = {}  # the checks of each later level, by level
    for result in suite.results():
        counts[result.outcome] += 1
        line = f"{result.outcome.upper():4} ({result.since})  {result.name}"
        if result.detail:
            line += f": {result.detail}"
        if result.why:
            line += f" [why: {result.why}]"
        print(line, flush=True)
        if result.outcome == "info":
            failing = " (would fail)" if result.as_required == "fail" else ""
            above.setdefault(result.since, []).append(result.name + failing)
    later = [level for level in LEVELS if not suite.required_at(level)]
    for level in later:
        names = above.get(level, [])
        count = f"{len(names)} check" + ("s" if len(names) > 1 else "")
        print(f"{level} adds {count}: {', '.join(names)}" if names else f"{level} adds none of these checks")
    if not later:
        print(f"{suite.level} is the newest level this suite knows")
    print(
        f"conformance at {suite.level}: {counts['pass']} pass, {counts['fail']} fail, {counts['skip']} skip, "
        f"{counts['info']} info against {args.url}"
    )
    return 1 if counts["fail"] else 0


if __name__ == "__main__":
    sys.exit(main())
