"""`python -m env_client.conformance URL`: one line per check, a summary, exit 1 on a failure."""

from __future__ import annotations

import argparse
import os
import sys

from . import run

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
    args = parser.parse_args(argv)
    counts = {"pass": 0, "fail": 0, "skip": 0}
    for result in run(args.url, args.token, args.env or None, args.max_envs, args.only):
        counts[result.outcome] += 1
        line = f"{result.outcome.upper():4}  {result.name}"
        print(f"{line}: {result.detail}" if result.detail else line, flush=True)
    print(f"conformance: {counts['pass']} pass, {counts['fail']} fail, {counts['skip']} skip against {args.url}")
    return 1 if counts["fail"] else 0


if __name__ == "__main__":
    sys.exit(main())
