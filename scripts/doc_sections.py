"""Docs pages written by several scripts: each script owns one marked section
of the page and rewrites only that, leaving the others as they are."""

from __future__ import annotations

from pathlib import Path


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
