"""Every experiment page under docs/results/ regenerates, number for number,
from the committed raw records alone (scripts/experiments/harness.py report),
with every figure it links: nothing on it comes from a run that is not in
the repository. (The figures are rendered but not compared: PNG bytes
depend on the matplotlib build.)"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HARNESS = ROOT / "scripts" / "experiments" / "harness.py"
DEFS = sorted((ROOT / "scripts" / "experiments" / "defs").glob("*.toml"))
REPORTED = [d.stem for d in DEFS if (ROOT / "docs" / "results" / f"{d.stem}.md").exists()]


@pytest.mark.parametrize("name", REPORTED)
def test_the_page_regenerates_from_its_records(name: str, tmp_path: Path) -> None:
    out = tmp_path / f"{name}.md"
    subprocess.run(
        [sys.executable, str(HARNESS), "report", name, "--out", str(out)], check=True, capture_output=True, text=True
    )
    committed = (ROOT / "docs" / "results" / f"{name}.md").read_text()
    assert out.read_text() == committed, f"docs/results/{name}.md does not match its records"
    figures = re.findall(r"!\[[^]]*\]\(([^)]+)\)", committed)
    for figure in figures:  # rendered beside the page, and committed
        assert (tmp_path / figure).is_file(), f"{figure} was not rendered"
        assert (ROOT / "docs" / "results" / figure).is_file(), f"docs/results/{figure} is not committed"


def test_an_experiment_that_tunes_on_its_evaluation_seeds_is_refused(tmp_path: Path) -> None:
    sys.path.insert(0, str(HARNESS.parent))
    import harness

    bad = tmp_path / "bad.toml"
    bad.write_text('about = "x"\neval_seeds = [0, 1]\ntuning_seeds = [1, 100]\n[tasks]\n')
    old = harness.DEFS
    harness.DEFS = tmp_path
    try:
        with pytest.raises(SystemExit, match=r"\[1\] are both tuning and evaluation seeds"):
            harness.load("bad")
    finally:
        harness.DEFS = old


def test_every_experiment_file_parses_and_keeps_its_seeds_apart() -> None:
    sys.path.insert(0, str(HARNESS.parent))
    import harness

    assert DEFS, "no experiment files"
    for d in DEFS:
        exp = harness.load(d.stem)
        for task in exp["tasks"].values():
            assert task["arms"], d
            assert task["reference"] != task["random"], d
        for cand, base in harness.comparisons(exp):
            assert any(cand in t["arms"] and base in t["arms"] for t in exp["tasks"].values()), (d, cand, base)


def test_the_headline_of_results_md_regenerates(tmp_path: Path) -> None:
    results = tmp_path / "RESULTS.md"
    committed = (ROOT / "docs" / "RESULTS.md").read_text()
    results.write_text(committed)
    subprocess.run(
        [sys.executable, str(HARNESS), "headline", "--file", str(results)], check=True, capture_output=True, text=True
    )
    assert "<!-- headline:begin -->" in committed
    assert results.read_text() == committed, "docs/RESULTS.md's headline does not match the records"
