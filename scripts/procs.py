"""The env-server's command line, and process trees read from /proc, for the tests and
the scripts that start and watch a server and its worker processes."""

from __future__ import annotations

import os
import sys


def python_server(log_level: str) -> list[str]:
    """This Python's env-server on a free port (its first line of output says which),
    exiting when its parent does."""
    return [sys.executable, "-m", "env_server", "serve", "--port", "0", "--exit-with-parent", "--log-level", log_level]


def descendants(pid: int) -> set[int]:
    """pid's descendants."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    parents[int(entry)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def rss_kib(pid: int) -> int:
    """Resident memory of pid and its descendants (an env-server's worker processes)."""
    total = 0
    for p in {pid, *descendants(pid)}:
        try:
            with open(f"/proc/{p}/status") as f:
                total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        except (OSError, StopIteration):
            pass
    return total
