"""Docs pages written by several scripts: each script owns one marked section
of the page and rewrites only that, leaving the others as they are, and the raw
results beside it that the section can be rewritten from (`--from-json`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: The top of docs/BENCHMARKS.md; each section below it is written by its own script.
BENCHMARKS_INTRO = (
    "# Benchmarks\n\nEach section is written by the script it names; rerun that script to "
    "refresh it. The machine is shared and noisy: compare ratios taken in one run."
)


def add_from_json(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--from-json",
        type=Path,
        default=None,
        metavar="RESULTS",
        help="measure nothing: rewrite the page's section from these saved results",
    )


def write_results(results: dict, path: Path) -> None:
    """The raw results (the machine included, so that the section can be
    rewritten from this file alone: `--from-json`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=1) + "\n")


def read_results(from_json: Path, json_path: Path) -> dict:
    """The saved results of `--from-json`, copied to `json_path` where that is another file."""
    results = json.loads(from_json.read_text())
    if from_json.resolve() != json_path.resolve():
        write_results(results, json_path)
    return results


def write_section(path: Path, name: str, script: str, lines: list[str], intro: str) -> None:
    """Replace (or append) the section `name` that `script` writes in `path`;
    a new page starts with `intro`."""
    begin = f"<!-- {name}:begin (written by {script}) -->"
    end = f"<!-- {name}:end -->"
    section = "\n".join([begin, *lines, end]) + "\n"
    if path.exists():
        text = path.read_text()
        if begin in text and end in text:
            pre, rest = text.split(begin, 1)
            post = rest.split(end, 1)[1].lstrip("\n")
            text = pre + section + ("\n" + post if post else "")
        else:
            text = text.rstrip("\n") + "\n\n" + section
    else:
        text = intro.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
