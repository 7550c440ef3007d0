"""Run many `agent train` runs (algorithms x seeds x config variants) and read
their metrics back: the part every experiment script shares.

A run lives in `<out>/<variant>/<algo>-seed<S>/` (`<out>/<algo>-seed<S>/` when the
variant is unnamed) with its log beside it. A run is complete when it has
`experiment-done.json` and its resolved `config.toml` has every value the sweep
asks for, so an interrupted sweep resumes where it stopped and a changed sweep
reruns only what changed.

Also a command line for ad-hoc sweeps (tuning), for example

    .venv/bin/python scripts/experiments/sweep.py --env CartPole-v1 --algos bt-dqn \
        --seeds 0 1 2 3 4 --variant rho0.5 --set backtrack.rho=0.5 --jobs 2
"""

from __future__ import annotations

import argparse
import collections
import datetime as _dt
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import doc_sections  # noqa: E402  (scripts/doc_sections.py)
import machine  # noqa: E402  (scripts/machine.py)

#: The agent binary; $AGENT_BIN picks another (a copy, so that rebuilding the
#: work tree mid-sweep does not change the runs still to come).
AGENT = Path(os.environ.get("AGENT_BIN", ROOT / "target" / "release" / "agent"))
DOCS = ROOT / "docs"
RESULTS_MD = DOCS / "EARLIER_RESULTS.md"
RESULTS_DIR = DOCS / "results"
DONE_MARKER = "experiment-done.json"


def log(msg: str) -> None:
    print(f"[sweep] {msg}", file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Run:
    algo: str
    env: str
    seed: int
    steps: int
    variant: str = ""
    preset: str | None = None
    #: `--set KEY=VALUE` overrides, VALUE in TOML syntax.
    sets: tuple[str, ...] = field(default=())

    def path(self, out: Path) -> Path:
        return (out / self.variant if self.variant else out) / f"{self.algo}-seed{self.seed}"

    def command(self, out: Path) -> list[str]:
        cmd = [
            str(AGENT),
            "train",
            "--algo",
            self.algo,
            "--env",
            self.env,
            "--steps",
            str(self.steps),
            "--seed",
            str(self.seed),
            "--run-dir",
            str(self.path(out)),
        ]
        if self.preset:
            cmd += ["--preset", self.preset]
        for s in self.sets:
            cmd += ["--set", s]
        return cmd

    def expected(self) -> dict:
        """Dotted config key -> the value the resolved config must hold."""
        want = {"algo": self.algo, "env_id": self.env, "seed": self.seed, "total_steps": self.steps}
        for s in self.sets:
            key, value = s.split("=", 1)
            want[key.strip()] = set_value(value)
        return want


def set_value(value: str):
    """A `--set` value as the agent reads it: TOML if it parses as one, else the bare string."""
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value


def lookup(cfg: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(cfg, dict) or part not in cfg:
            return None
        cfg = cfg[part]
    return cfg


#: The sampler's prefix of an algorithm's name: `[bt-][per-]LEARNER`.
SAMPLER_PREFIX = {"uniform": "", "per": "per-", "bt": "bt-", "bt+per": "bt-per-"}
#: Config keys that name the algorithm: the pair, the old one-field alias,
#: and the learner families' own tables.
ALGO_KEYS = {"algo", "learner", "sampler", "sac"}


def beyond_algo(diff: list[str]) -> set[str]:
    """The dotted keys of a `config_diff` that do not name the algorithm."""
    return {k for k in diff if k.split(".")[0] not in ALGO_KEYS}


def algo_of(cfg: dict) -> str:
    """A resolved config's algorithm name (`algo` in configs written before
    the learner and the sampler were apart)."""
    return cfg.get("algo") or SAMPLER_PREFIX[cfg["sampler"]] + cfg["learner"]


def is_complete(run: Run, out: Path) -> bool:
    path = run.path(out)
    if not (path / DONE_MARKER).exists() or not (path / "config.toml").exists():
        return False
    cfg = tomllib.loads((path / "config.toml").read_text())
    cfg["algo"] = algo_of(cfg)
    differs = {k: v for k, v in run.expected().items() if lookup(cfg, k) != v}
    if differs:
        log(f"{path.relative_to(out)}: config differs from the sweep's {differs}; rerunning")
    return not differs


def records(path: Path, kind: str) -> list[dict]:
    """The metrics.jsonl records of one kind (`episode`, `interval`, `eval`), in order."""
    f = path / "metrics.jsonl"
    if not f.exists():
        return []
    out = []
    for line in f.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # a torn last line of an interrupted run
            continue
        if rec.get("kind") == kind:
            out.append(rec)
    return out


def by_step(path: Path, kind: str) -> dict[int, dict]:
    """step -> the last record of that kind written at that step."""
    return {int(r["step"]): r for r in records(path, kind)}


def latest_checkpoint(run_dir: Path) -> Path:
    """The checkpoint directory a run's `checkpoints/latest` names."""
    checkpoints = run_dir / "checkpoints"
    return checkpoints / (checkpoints / "latest").read_text().strip()


def marker(run: Run, out: Path) -> dict:
    return json.loads((run.path(out) / DONE_MARKER).read_text())


def _one(run: Run, out: Path, label: str) -> str | None:
    path = run.path(out)
    if path.exists():  # an interrupted or stale run: start it over
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = run.command(out)
    log(f"{label} {shlex.join(cmd)}")
    commit, binary = git_commit(), agent_version()  # at the start: the code the run is made with
    t0 = time.monotonic()
    with open(path.parent / f"{path.name}.log", "w") as logf:
        rc = subprocess.run(cmd, cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT).returncode
    wall = time.monotonic() - t0
    if rc != 0:
        log(f"{label} failed (exit {rc}); see {path.parent / (path.name + '.log')}")
        return str(path.relative_to(out))
    (path / DONE_MARKER).write_text(
        json.dumps(
            {
                "algo": run.algo,
                "seed": run.seed,
                "steps": run.steps,
                "variant": run.variant,
                "wall_s": round(wall, 1),
                "commit": commit,
                "binary": binary,
                "finished": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            }
        )
        + "\n"
    )
    log(f"{label} done in {wall:.0f} s")
    return None


def run_all(runs: list[Run], out: Path, jobs: int = 1, max_minutes: float | None = None) -> dict:
    """Run what is not complete, `jobs` at a time; returns {"not_run": [...], "minutes": m}.

    Give `runs` seed-major, so that a sweep cut short still has every
    algorithm on the same seeds."""
    out.mkdir(parents=True, exist_ok=True)
    if not AGENT.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "agent"], cwd=ROOT, check=True)
    t_start = time.monotonic()
    todo = [r for r in runs if not is_complete(r, out)]
    log(f"{len(runs) - len(todo)} of {len(runs)} runs complete; {len(todo)} to run, {jobs} at a time")
    not_run: list[str] = []

    def job(i: int, run: Run) -> str | None:
        elapsed = (time.monotonic() - t_start) / 60
        if max_minutes is not None and elapsed >= max_minutes:
            return str(run.path(out).relative_to(out))
        if is_complete(run, out):  # another sweep over the same folder did it meanwhile
            return None
        return _one(run, out, f"[{i}/{len(todo)}]")

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for failed in pool.map(job, range(1, len(todo) + 1), todo):
            if failed:
                not_run.append(failed)
    return {"not_run": not_run, "minutes": (time.monotonic() - t_start) / 60}


# --------------------------------------------------------------------------- report helpers


def machine_line() -> str:
    gib = machine.memory_gib()
    mem = "" if gib is None else f", {gib:.0f} GiB RAM"
    return (
        f"{machine.cpu_model()}, {os.cpu_count()} logical CPUs{mem}; {platform.system()} {platform.release()}; CPU only"
    )


def git_commit() -> str:
    try:
        c = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True
        ).stdout.splitlines()
        # The experiment scripts' own outputs do not count.
        dirty = [ln[3:] for ln in status if not ln[3:].startswith(("docs/EARLIER_RESULTS.md", "docs/results"))]
        if not dirty:
            return f"`{c}`"
        more = f", and {len(dirty) - 6} more" if len(dirty) > 6 else ""
        return f"`{c}`, plus uncommitted changes in the work tree: " + ", ".join(f"`{d}`" for d in dirty[:6]) + more
    except (OSError, subprocess.CalledProcessError):
        return "`unknown`"


def agent_version() -> str:
    """`agent --version` of the binary the runs use: since build.rs, the commit it was built from."""
    try:
        out = subprocess.run([str(AGENT), "--version"], capture_output=True, text=True, check=True)
        return f"`{out.stdout.strip()}`"
    except (OSError, subprocess.CalledProcessError):
        return "`unknown`"


def commits(markers: list[dict]) -> str:
    """The binaries the runs were made with and the work tree's commit then (as their markers
    say; older markers have the work tree's only), and the commit aggregating them."""
    made = collections.Counter(
        f"{m['binary']} from a work tree at {m.get('commit', 'not recorded')}"
        if m.get("binary")
        else m.get("commit", "not recorded")
        for m in markers
    )
    runs = "; ".join(f"{c} ({n} run{'s' if n > 1 else ''})" for c, n in made.most_common())
    return f"runs made at {runs}; aggregated at {git_commit()}"


def run_dates(markers: list[dict]) -> str:
    days = sorted(m["finished"] for m in markers if m.get("finished"))
    if not days:
        return ""
    span = days[0][:10] if days[0][:10] == days[-1][:10] else f"{days[0][:10]} to {days[-1][:10]}"
    return f" (runs finished {span}, {days[0][11:16]}-{days[-1][11:16]} UTC{days[-1][19:]})"


def write_section(name: str, script: str, body: list[str]) -> None:
    """Replace (or append) the section of docs/EARLIER_RESULTS.md that `script` owns."""
    doc_sections.write_section(
        RESULTS_MD,
        name,
        script,
        body,
        "# Results\n\nLearning-curve experiments with the `agent` binary. Each section is "
        "written by the script it names; rerun that script to refresh it.",
    )
    log(f"wrote {RESULTS_MD.relative_to(ROOT)} ({name})")


def save_figure(fig, name: str, dpi: float | None = None) -> Path:
    """Lay fig out, write it to docs/results/<name>.png (at dpi, else the figure's), close it; the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = RESULTS_DIR / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def config_diff(paths: list[Path]) -> list[str]:
    """The dotted config keys whose values differ between these runs' configs."""

    def flat(d, pre=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{pre}{k}.")
            else:
                yield f"{pre}{k}", v

    flats = [dict(flat(tomllib.loads((p / "config.toml").read_text()))) for p in paths]
    keys = sorted(set().union(*flats)) if flats else []
    return [k for k in keys if len({repr(f.get(k)) for f in flats}) > 1]


# --------------------------------------------------------------------------- CLI


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--env", required=True)
    ap.add_argument("--algos", nargs="+", default=["dqn", "per-dqn", "bt-dqn"])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--preset")
    ap.add_argument("--variant", default="", help="subfolder name for this config variant")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1)")
    ap.add_argument("--max-minutes", type=float)
    args = ap.parse_args()
    runs = [
        Run(a, args.env, s, args.steps, args.variant, args.preset, tuple(args.sets))
        for s in args.seeds
        for a in args.algos
    ]
    res = run_all(runs, args.out.resolve(), args.jobs, args.max_minutes)
    log(f"finished in {res['minutes']:.1f} min; not run: {res['not_run'] or 'none'}")
    return 1 if res["not_run"] else 0


if __name__ == "__main__":
    sys.exit(main())
