#!/usr/bin/env python3
"""Experiments as data, runs as raw records, statistics with rliable.

An experiment is a TOML file in scripts/experiments/defs/ (its name is the
file's stem): tasks (env, budget, evaluation schedule, the normalising
`random` and `reference` scores, `reference_from` saying where the
reference comes from, `random_from` where random is not harness.py
random's; `metric = "q_error"` scores the grid world's mean |Q - Q*| at
each log interval instead of the evaluation returns), each with arms, the evaluation seeds and any tuning seeds
(never the same), and `[compare]`: which arm is a candidate against which
base (or bases, a list). An arm is a list of `agent train` flags, or a
table `{ sb3 = "dqn" }` (optionally `threads = N`, and `seeds = [...]`,
fewer evaluation seeds than the task's where SB3's runs cost more):
Stable-Baselines3's algorithm with rl-baselines3-zoo's hyperparameters for
the env (scripts/sb3/run.py, run with $SB3_PYTHON or --sb3-python, default
.venv-sb3/bin/python; without it SB3 arms are skipped, saying so).

    .venv/bin/python scripts/experiments/harness.py run NAME [--jobs 2] [--agent PATH] [--sb3-python PATH]
    .venv/bin/python scripts/experiments/harness.py report NAME [--out PATH]
    .venv/bin/python scripts/experiments/harness.py headline [--file PATH]
    .venv/bin/python scripts/experiments/harness.py random ENV_ID [--episodes 200] [--kwargs JSON]

(`--defs DIR` and `--records DIR` before the command read the experiment
files and the records elsewhere.) `run` trains every (task, arm, seed)
whose record is missing (so it resumes a cut-short experiment) and writes
each finished run's record at once: docs/results/runs/NAME/TASK-ARM-seedS.json,
a few kilobytes. Every record has the evaluation points with every
episode's return, the run's wall time on its own clock (`wall_s`) and
around its process (`outer_wall_s`), `env_steps_per_s` (its env steps over
`wall_s`), `peak_rss_mib` (the peak of its process tree's summed RSS,
sampled every 0.5 s: the agent with its env-server, or SB3's one process;
never below the top process's own peak from wait4) and
`config_sha256`. An agent run's record adds the agent's `--version` (its
commit), its resolved config and the timing breakdown; an SB3 run's, the
versions (`sb3`, `versions`) and the hyperparameters it ran with in place
of the config (config_sha256 is of their sorted JSON). `report` reads only
those records. The page opens with what it measures (METRIC) and what the
runs cost (total and median wall time); then per task and arm the final
greedy return and the area under the evaluation curve (the mean of the
evaluation means over the run: sample efficiency), both normalised as
(x - random) / (reference - random); the interquartile mean over seeds with
a stratified bootstrap 95% interval, and the probability that the
candidate beats its base with its interval (rliable). Figures (rliable's,
PNGs under docs/results/NAME/, rendered the same every time): per task the
IQM sample-efficiency curve with its band, and performance profiles of
the final score; where every task has the same seeds for all arms, an
aggregate table across tasks. It prints the Markdown and writes it to
docs/results/NAME.md (or --out, the figures beside it).
`headline` rewrites the two generated blocks of docs/RESULTS.md, from the
records alone: at the top, BT against its base on the paper's eight tasks
listed in scripts/experiments/headline.toml (the normalised AUC's IQM of
each, the relative improvement and the probability of improvement with
their intervals, per family the aggregate beside the paper's figure, and
a reading of what each interval shows, no more);
below it, the index of every experiment file with how many of its runs
have records. `random` measures a uniform-action policy's mean return
on a gymnasium env.

Tuning apart from evaluation: an optional `[tuning]` table names a config
`key` (passed as `--set key=value`, or as `FLAG value` where it names a
`flag`, e.g. `--lr` for all three learning rates), its `values` and the `arms` it tunes
(agent arms that do not set the key themselves; each gets the same grid
and rule). `run` first runs the grid on the tuning seeds (records under
docs/results/runs/NAME/tuning/TASK-ARM-KEY=VALUE-seedS.json), then the
evaluation seeds, each tuned arm with the value of the rule fixed here
(TUNING_RULE: the highest IQM of the normalised AUC over the tuning seeds,
ties to the earlier value). `report` shows the grid's table and refuses an
evaluation record that ran another value than the rule chooses.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import tomllib

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import procs  # noqa: E402  (scripts/procs.py)

DEFS = Path(__file__).resolve().parent / "defs"
RECORDS = ROOT / "docs" / "results" / "runs"
SB3_RUNNER = ROOT / "scripts" / "sb3" / "run.py"
HEADLINE = Path(__file__).resolve().parent / "headline.toml"
RESULTS_MD = ROOT / "docs" / "RESULTS.md"
MARKERS = ("<!-- headline:begin -->", "<!-- headline:end -->")
INDEX_MARKERS = ("<!-- experiments:begin -->", "<!-- experiments:end -->")
BOOTSTRAP_REPS = 2_000
#: Seconds between samples of a run's process-tree RSS.
RSS_EVERY = 0.5


def load(name: str) -> dict:
    exp = tomllib.loads((DEFS / f"{name}.toml").read_text())
    evaluated = {s for task, t in exp["tasks"].items() for arm in t["arms"] for s in arm_seeds(exp, task, arm)}
    overlap = set(exp.get("tuning_seeds", [])) & (set(exp["eval_seeds"]) | evaluated)
    if overlap:
        raise SystemExit(f"{name}: seeds {sorted(overlap)} are both tuning and evaluation seeds")
    if "tuning" in exp:
        key = exp["tuning"]["key"]
        if not exp.get("tuning_seeds"):
            raise SystemExit(f"{name}: [tuning] without tuning_seeds")
        if key in HARNESS_KEYS:
            raise SystemExit(f"{name}: the harness sets {key} itself; it cannot be tuned")
        for arm in exp["tuning"]["arms"]:
            specs = {task: t["arms"][arm] for task, t in exp["tasks"].items() if arm in t["arms"]}
            if not specs:
                raise SystemExit(f"{name}: tuned arm {arm} is in no task")
            for task, spec in specs.items():
                if is_sb3(spec):
                    raise SystemExit(f"{name}: {task} arm {arm} is an SB3 arm: it runs the zoo's hyperparameters")
                if sets(spec, key):
                    raise SystemExit(f"{name}: {task} arm {arm} already sets {key}, the tuning key")
    return exp


#: Config keys the harness sets on every run (from the task and the seed).
HARNESS_KEYS = ("total_steps", "seed", "eval_interval", "eval_episodes")


def sets(flags: list[str], key: str) -> bool:
    """Whether `agent train` flags set a config key (`--set key=...`, or its flag `--key-name`)."""
    flag = "--" + key.replace("_", "-")
    return any(
        f == flag or f.startswith(flag + "=") or (before == "--set" and f.split("=")[0].strip() == key)
        for before, f in zip(["", *flags], [*flags, ""], strict=True)
    )


def fmt(value) -> str:
    """A tuning value as `--set` and the record's file name spell it."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def tuning_flags(exp: dict, value) -> list[str]:
    """How a tuning value reaches `agent train`: `FLAG VALUE` where [tuning] names a `flag`
    (`--lr` sets lr, actor_lr and critic_lr alike, for the actor-critics), else `--set key=VALUE`."""
    tuning = exp["tuning"]
    return [tuning["flag"], fmt(value)] if "flag" in tuning else ["--set", f"{tuning['key']}={fmt(value)}"]


def tuned(exp: dict, task: str, arm: str) -> bool:
    return "tuning" in exp and arm in exp["tuning"]["arms"] and arm in exp["tasks"][task]["arms"]


def rel(path: Path) -> str:
    """path from the repository root where it is inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def record_path(name: str, task: str, arm: str, seed: int) -> Path:
    return RECORDS / name / f"{task}-{arm}-seed{seed}.json"


def comparisons(exp: dict) -> list[tuple[str, str]]:
    """[compare]'s (candidate, base) pairs: `cand = "base"` or `cand = ["base", "other base"]`."""
    return [
        (cand, base)
        for cand, bases in exp.get("compare", {}).items()
        for base in ([bases] if isinstance(bases, str) else bases)
    ]


def tuning_path(name: str, exp: dict, task: str, arm: str, value, seed: int) -> Path:
    return RECORDS / name / "tuning" / f"{task}-{arm}-{exp['tuning']['key']}={fmt(value)}-seed{seed}.json"


def tuning_runs(exp: dict) -> list[tuple[str, str, object, int]]:
    """The grid on the tuning seeds, seed by seed, for every tuned arm of every task."""
    return [
        (task, arm, v, s)
        for task in exp["tasks"]
        for s in exp.get("tuning_seeds", [])
        for v in exp["tuning"]["values"]
        for arm in exp["tasks"][task]["arms"]
        if tuned(exp, task, arm)
    ]


def arm_seeds(exp: dict, task: str, arm: str) -> list[int]:
    """An arm's evaluation seeds: an SB3 arm's own `seeds`, else its task's, else the experiment's."""
    t = exp["tasks"][task]
    spec = t["arms"][arm]
    return spec["seeds"] if is_sb3(spec) and "seeds" in spec else t.get("seeds", exp["eval_seeds"])


def runs(exp: dict) -> list[tuple[str, str, int]]:
    """Seed by seed, every arm of a seed together: a cut-short experiment
    still compares its arms on the seeds it reached."""
    out = []
    for task, t in exp["tasks"].items():
        for s in sorted({s for arm in t["arms"] for s in arm_seeds(exp, task, arm)}):
            out += [(task, arm, s) for arm in t["arms"] if s in arm_seeds(exp, task, arm)]
    return out


def measure(cmd: list[str], env: dict | None = None) -> tuple[str, float, float]:
    """Run cmd to its end: its stdout, the wall time around it, and the peak RSS
    of its process tree in MiB: the sum over the tree, sampled every RSS_EVERY s,
    and never less than wait4's peak of the process itself (exact, teardown
    included, but never below this process's own RSS when it forked: ~35 MiB)."""
    peak, done = [0], threading.Event()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env)

        def sample() -> None:  # never waits on p: wait4 below reaps it
            while not done.wait(RSS_EVERY):
                peak[0] = max(peak[0], procs.rss_kib(p.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            _, status, usage = os.wait4(p.pid, 0)
        finally:
            done.set()
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        sampler.join()
        out.seek(0)
        err.seek(0)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}:\n{err.read()[-2000:]}")
        return out.read(), wall, round(max(peak[0], usage.ru_maxrss) / 1024, 1)


def is_sb3(spec) -> bool:
    """An arm is a list of `agent train` flags or a table { sb3 = "dqn" } (scripts/sb3/run.py)."""
    return isinstance(spec, dict)


def train_agent(agent: Path, exp: dict, task: str, arm: str, seed: int, extra: list[str]) -> dict:
    t = exp["tasks"][task]
    with tempfile.TemporaryDirectory(prefix="exp-") as tmp:
        run = Path(tmp) / "run"
        cmd = [
            str(agent),
            "train",
            "--env",
            t["env"],
            "--steps",
            str(t["steps"]),
            "--seed",
            str(seed),
            "--run-dir",
            str(run),
            "--set",
            f"eval_interval={t['eval_interval']}",
            "--set",
            f"eval_episodes={t['eval_episodes']}",
            *t["arms"][arm],
            *extra,
        ]
        _, outer, rss = measure(cmd, env={**os.environ, "RUST_LOG": "warn"})
        lines = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        config = (run / "config.toml").read_text()
    version = subprocess.run([str(agent), "--version"], capture_output=True, text=True, check=True).stdout.strip()
    timing = next(line for line in lines if line["kind"] == "timing")
    return {
        "agent": version,
        "command": cmd[1:3] + [c for c in cmd[3:] if not c.startswith(tmp)],
        "config_sha256": hashlib.sha256(config.encode()).hexdigest(),
        "config": config,
        "evals": [
            {
                "step": line["step"],
                "mean": line["mean_return"],
                "returns": line.get("returns"),
                "success_rate": line.get("success_rate"),
            }
            for line in lines
            if line["kind"] == "eval"
        ],
        # The grid world's mean |Q - Q*| per action class at each log interval (metric = "q_error").
        "q_error": [
            {"step": line["step"], "by_action": line["q_error"]}
            for line in lines
            if line["kind"] == "interval" and line.get("q_error")
        ],
        "wall_s": timing["wall_s"],
        "outer_wall_s": outer,
        "peak_rss_mib": rss,
        "env_steps_per_s": timing["step"] / timing["wall_s"],
        "timing": timing,
    }


def train_sb3(python: Path, exp: dict, task: str, arm: str, seed: int) -> dict:
    t, spec = exp["tasks"][task], exp["tasks"][task]["arms"][arm]
    cmd = [
        str(SB3_RUNNER.relative_to(ROOT)),
        "--algo",
        spec["sb3"],
        "--env",
        t["env"],
        "--seed",
        str(seed),
        "--steps",
        str(t["steps"]),
        "--eval-interval",
        str(t["eval_interval"]),
        "--eval-episodes",
        str(t["eval_episodes"]),
    ]
    cmd += ["--threads", str(spec["threads"])] if "threads" in spec else []
    out, outer, rss = measure([str(python), str(ROOT / cmd[0]), *cmd[1:]])
    res = json.loads(out.strip().splitlines()[-1])
    hyper = json.dumps(res["hyperparameters"], sort_keys=True)
    return {
        "sb3": res["system"],
        "versions": res["versions"],
        "command": cmd,
        "config_sha256": hashlib.sha256(hyper.encode()).hexdigest(),
        "hyperparameters": res["hyperparameters"],
        "evals": [
            {"step": e["step"], "mean": e["mean"], "returns": e["returns"], "success_rate": None} for e in res["evals"]
        ],
        # The run's own clock (from its first import), as the agent's timing record.
        "wall_s": res["inner_wall_s"],
        "outer_wall_s": outer,
        "peak_rss_mib": rss,
        "env_steps_per_s": res["steps"] / res["inner_wall_s"],
        "timing": {k: res[k] for k in ("import_s", "setup_s", "learn_s", "eval_s", "torch_num_threads", "device")},
    }


def train(
    args: argparse.Namespace, name: str, exp: dict, task: str, arm: str, seed: int, path: Path, value=None
) -> Path:
    """One run written to path; value: the tuning key's value for a tuned arm."""
    t = exp["tasks"][task]
    tuning = {} if value is None else {"tuning": {"key": exp["tuning"]["key"], "value": value}}
    extra = [] if value is None else tuning_flags(exp, value)
    run = (
        train_sb3(args.sb3_python, exp, task, arm, seed)
        if is_sb3(t["arms"][arm])
        else train_agent(args.agent, exp, task, arm, seed, extra)
    )
    record = {
        "experiment": name,
        "task": task,
        "arm": arm,
        "seed": seed,
        "env": t["env"],
        "steps": t["steps"],
        **tuning,
        **run,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written aside, then renamed: a harness stopped mid-write leaves no half record to skip on resume.
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(record, indent=1) + "\n")
    part.replace(path)
    return path


def run_cmd(args: argparse.Namespace) -> int:
    """The tuning grid first, then the evaluation seeds with each tuned arm's chosen value."""
    name, exp = args.name, load(args.name)

    def pool(jobs: list, fn) -> None:
        def one(job) -> None:
            print(f"done {rel(fn(*job))}", flush=True)

        with ThreadPoolExecutor(args.jobs) as p:
            list(p.map(one, jobs))

    chosen = {}
    if "tuning" in exp:
        key, grid = exp["tuning"]["key"], tuning_runs(exp)
        todo = [r for r in grid if not tuning_path(name, exp, *r).exists()]
        print(f"{name}: tuning {key}: {len(todo)} of {len(grid)} runs to do", flush=True)
        pool(
            todo,
            lambda task, arm, v, s: train(args, name, exp, task, arm, s, tuning_path(name, exp, task, arm, v, s), v),
        )
        for task, t in exp["tasks"].items():
            for arm in t["arms"]:
                if tuned(exp, task, arm):
                    chosen[task, arm] = choose(exp, name, task, arm)[0]
                    if chosen[task, arm] is None:
                        raise SystemExit(f"{name}: {task} {arm}: the tuning grid is incomplete")
                    print(f"{task} {arm}: {key} = {fmt(chosen[task, arm])} (the tuning rule)", flush=True)

    todo = [r for r in runs(exp) if not record_path(name, *r).exists()]
    print(f"{name}: {len(todo)} of {len(runs(exp))} runs to do", flush=True)
    sb3 = [r for r in todo if is_sb3(exp["tasks"][r[0]]["arms"][r[1]])]
    if sb3 and not args.sb3_python.exists():
        print(
            f"skipping {len(sb3)} SB3 runs: {args.sb3_python} not found (create it with `python3 -m venv "
            ".venv-sb3 && .venv-sb3/bin/python -m pip install -r scripts/sb3/requirements.txt`, or point "
            "SB3_PYTHON or --sb3-python at one)",
            flush=True,
        )
        todo = [r for r in todo if r not in sb3]
    pool(
        todo,
        lambda task, arm, s: train(
            args, name, exp, task, arm, s, record_path(name, task, arm, s), chosen.get((task, arm))
        ),
    )
    return 0


def points(t: dict, rec: dict) -> list[tuple[int, float]]:
    """A run's curve of its task's metric: (step, greedy evaluation mean) by default; with
    `metric = "q_error"`, (step, mean |Q - Q*| over the action classes) at each log interval,
    which `random` (the untrained nets' error) and `reference` (0, exact Q*) normalise."""
    if t.get("metric") == "q_error":
        return [(q["step"], float(np.mean(list(q["by_action"].values())))) for q in rec["q_error"]]
    return [(e["step"], e["mean"]) for e in rec["evals"]]


def scores(exp: dict, name: str, task: str, arm: str, value=None) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Per seed: the normalised final return and area under the curve (of the
    evaluation seeds, or with a tuning value of the tuning seeds)."""
    t = exp["tasks"][task]
    lo, hi = t["random"], t["reference"]
    final, auc, seeds = [], [], []
    for s in arm_seeds(exp, task, arm) if value is None else exp["tuning_seeds"]:
        path = record_path(name, task, arm, s) if value is None else tuning_path(name, exp, task, arm, value, s)
        if not path.exists():
            continue
        rec = json.loads(path.read_text())
        means = [v for _, v in points(t, rec)]
        final.append((means[-1] - lo) / (hi - lo))
        auc.append((float(np.mean(means)) - lo) / (hi - lo))
        seeds.append(s)
    return np.array(final), np.array(auc), seeds


TUNING_RULE = (
    "the value with the highest IQM of the normalised AUC over the tuning seeds (ties: the earlier value in the grid)"
)


def choose(exp: dict, name: str, task: str, arm: str) -> tuple[object, dict]:
    """TUNING_RULE's value for a tuned arm (None until every value has every
    tuning seed), and per value the IQM of the AUC and its number of seeds."""
    from rliable import metrics

    table, best = {}, None
    for v in exp["tuning"]["values"]:
        auc = scores(exp, name, task, arm, v)[1]
        table[v] = (float(metrics.aggregate_iqm(auc)) if len(auc) else None, len(auc))
    if all(n == len(exp["tuning_seeds"]) for _, n in table.values()):
        for v, (iqm, _) in table.items():
            if best is None or iqm > table[best][0]:  # strictly: a tie keeps the earlier value
                best = v
    return best, table


def tuning_lines(exp: dict, name: str) -> list[str]:
    """Per tuned arm and value the IQM of the AUC on the tuning seeds, the chosen value in bold."""
    key, values, seeds = exp["tuning"]["key"], exp["tuning"]["values"], exp["tuning_seeds"]
    lines = [
        f"## Tuning `{key}` over {', '.join(fmt(v) for v in values)}, on tuning seeds {', '.join(map(str, seeds))}",
        "",
        f"The rule, fixed in the harness: per task and tuned arm, {TUNING_RULE}; the evaluation runs below "
        f"use it. A cell is the IQM of the normalised AUC over the tuning seeds; the chosen value in bold. "
        f"Records: `{rel(RECORDS / name / 'tuning')}/`.",
        "",
        "| task | arm | " + " | ".join(f"{key}={fmt(v)}" for v in values) + " |",
        "|---|---|" + "---:|" * len(values),
    ]
    for task, t in exp["tasks"].items():
        for arm in (a for a in t["arms"] if tuned(exp, task, a)):
            best, table = choose(exp, name, task, arm)
            cells = []
            for v in values:
                iqm, n = table[v]
                cell = "not run" if iqm is None else f"{iqm:.3f}"
                cell += "" if iqm is None or n == len(seeds) else f" ({n} of {len(seeds)} seeds)"
                cells.append(f"**{cell}**" if v == best else cell)
            lines.append(f"| {task} | {arm} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def check_tuned(exp: dict, name: str, task: str, arm: str, recs: dict) -> None:
    """A tuned arm's evaluation records must have run the value its tuning records choose."""
    best = choose(exp, name, task, arm)[0]
    for s, rec in recs.items():
        ran = rec.get("tuning", {}).get("value")
        if ran != best or best is None:
            raise SystemExit(
                f"{rel(record_path(name, task, arm, s))} ran with {exp['tuning']['key']}={ran}, "
                f"but the tuning records choose {best}"
            )


def provenance(rec: dict) -> str:
    """The agent's commit, or the SB3 version, that made a record."""
    if "sb3" in rec:
        return f"SB3 {rec['versions']['stable_baselines3']}"
    return rec["agent"].split("commit ")[-1].rstrip(")")


METRIC = (
    "**Final return**: the mean return of a run's last greedy evaluation (its episodes on an env of their "
    "own). **AUC** (area under the curve: sample efficiency): the mean of all the run's evaluation means, each "
    "evaluation weighted alike. Both are **normalised** per task as (x - random) / (reference - random), so 0 "
    "is a uniform random policy and 1 the reference: *random* is the mean return of uniform random actions "
    "(`harness.py random ENV`, 200 episodes) and *reference* a score of the task named with its source, both "
    "in each task's heading. **IQM**: the interquartile mean over seeds, the mean of the middle 50% of runs. "
    "**Intervals**: 95% stratified bootstrap confidence intervals, {reps} resamples from a fixed seed. "
    "**P(X > Y)**: the probability of improvement, the chance that a run of X scores above a run of Y (ties "
    "count half), with its interval. The statistics and figures are rliable's."
)
#: Added to METRIC where a task scores the Q error instead of the return.
Q_ERROR_METRIC = (
    '**Q error** (tasks with `metric = "q_error"`): in place of the greedy evaluation\'s return, the mean '
    "|Q - Q*| over the action classes against the exact Q* (value iteration on the server) at every log "
    "interval; *final* is its last value and *AUC* the mean of all its values, normalised as above with "
    "*random* the untrained nets' error and *reference* 0 (exact Q*), so here too higher is better."
)


def estimate(scores, fn) -> tuple:
    """rliable's point estimate and 95% stratified bootstrap interval of `fn` over `scores`
    (a runs x tasks array, or a tuple of them for a comparison), drawn the same wherever the
    same scores are asked: rliable's StratifiedBootstrap draws from numpy's global state
    and arch's bootstraps from random_state, so both start from seed 0 here."""
    from rliable import library as rly

    np.random.seed(0)
    est, ci = rly.get_interval_estimates({"x": scores}, fn, reps=BOOTSTRAP_REPS, random_state=np.random.RandomState(0))
    return est["x"], ci["x"]


def fmt_ci(est, ci, form: str = "{:.3f}") -> str:
    """A point estimate and its interval, as rliable returns them."""
    x, lo, hi = (form.format(float(np.ravel(v)[0])) for v in (est, ci[0], ci[1]))
    return f"{x} [{lo}, {hi}]"


def median_of(recs: list[dict], key: str, digits: int = 0) -> str:
    xs = [r[key] for r in recs if r.get(key) is not None]
    return f"{np.median(xs):,.{digits}f}" if xs else "-"


def plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' if n != 1 else ''}"


def cost_line(exp: dict, name: str) -> str:
    """What the experiment's runs took, evaluation and tuning together, from their records."""
    tuning = [tuning_path(name, exp, *r) for r in tuning_runs(exp)] if "tuning" in exp else []
    paths = [p for p in [record_path(name, *r) for r in runs(exp)] + tuning if p.exists()]
    if not paths:
        return "**Cost**: no runs yet."
    recs = [json.loads(p.read_text()) for p in paths]
    walls = [r["wall_s"] for r in recs]
    measured = [r for r in recs if "peak_rss_mib" in r]
    line = (
        f"**Cost**: {plural(len(recs), 'run')} ({len(set(paths) & set(tuning))} of them tuning), "
        f"{sum(walls):,.0f} s of wall time in all ({sum(walls) / 3600:.1f} h), median "
        f"{np.median(walls):,.0f} s per run, on each run's own clock."
    )
    if not measured:
        return line + " (These records predate the harness's env steps per second and peak RSS.)"
    return (
        f"{line} Over the {plural(len(measured), 'record')} that measure them, medians: "
        f"{median_of(measured, 'env_steps_per_s')} env steps per second, "
        f"{median_of(measured, 'peak_rss_mib')} MiB peak RSS of the run's process tree."
    )


def save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight", metadata={"Software": None})  # no version stamp
    plt.close(fig)


def curve_figure(exp: dict, name: str, task: str, arms: list[str], path: Path) -> None:
    """IQM over seeds of the normalised evaluation mean at each evaluation step, one line per arm, with its
    95% stratified bootstrap band."""
    import matplotlib.pyplot as plt
    import scipy.stats
    import seaborn as sns
    from rliable import library as rly
    from rliable import plot_utils

    t = exp["tasks"][task]
    # rliable's aggregate_iqm (scipy's trim_mean over all runs and tasks), at every step at once.
    iqm_per_step = lambda x: scipy.stats.trim_mean(x.reshape(-1, x.shape[-1]), 0.25, axis=0)  # noqa: E731
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = dict(zip(arms, sns.color_palette("colorblind", n_colors=len(arms)), strict=True))
    for arm in arms:
        recs = [json.loads(record_path(name, task, arm, s).read_text()) for s in scores(exp, name, task, arm)[2]]
        n = min(len(points(t, r)) for r in recs)  # the steps every seed has
        means = np.array(
            [[(v - t["random"]) / (t["reference"] - t["random"]) for _, v in points(t, r)[:n]] for r in recs]
        )
        est, ci = rly.get_interval_estimates(
            {arm: means[:, None, :]}, iqm_per_step, reps=BOOTSTRAP_REPS, random_state=np.random.RandomState(0)
        )
        plot_utils.plot_sample_efficiency_curve(
            [step for step, _ in points(t, recs[0])[:n]],
            est,
            ci,
            [arm],
            colors=colors,
            ax=ax,
            xlabel="env steps",
            ylabel="normalised return, IQM",
            labelsize="large",
            ticklabelsize="medium",
        )
    ax.set_title(f"{task}: {t['env']}")
    ax.legend()
    save(fig, path)


def profile_figure(scores_by_arm: dict[str, np.ndarray], path: Path) -> None:
    """rliable's performance profiles: the fraction of runs whose score exceeds each threshold tau."""
    from unittest import mock

    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    allx = np.concatenate([x.ravel() for x in scores_by_arm.values()])
    taus = np.linspace(min(0.0, allx.min()), max(1.0, allx.max()), 51)
    # create_performance_profile takes no random_state: give its bootstrap one, for the same figure every time.
    seeded = functools.partial(rly.get_interval_estimates, random_state=np.random.RandomState(0))
    with mock.patch.object(rly, "get_interval_estimates", seeded):
        profiles, cis = rly.create_performance_profile(scores_by_arm, taus, reps=BOOTSTRAP_REPS)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        performance_profile_cis=cis,
        ax=ax,
        xlabel=r"normalised final return ($\tau$)",
        ylabel=r"fraction of runs with score $> \tau$",
        labelsize="large",
        ticklabelsize="medium",
    )
    ax.legend()
    save(fig, path)


def shared(exp: dict, name: str) -> tuple[list[str], list[str], list[int], bool]:
    """The arms with records on every task that has records, those tasks, the seeds all of them have there,
    and whether that is everything: every task and arm, with the same seeds for all."""
    have = {(task, arm): set(scores(exp, name, task, arm)[2]) for task, t in exp["tasks"].items() for arm in t["arms"]}
    tasks = [task for task, t in exp["tasks"].items() if any(have[task, arm] for arm in t["arms"])]
    if not tasks:
        return [], [], [], False
    arms = [a for a in exp["tasks"][tasks[0]]["arms"] if all(have.get((t, a)) for t in tasks)]
    common = set.intersection(*(have[t, a] for t in tasks for a in arms)) if arms else set()
    everything = tasks == list(exp["tasks"]) and all(have[k] == common for k in have)
    return arms, tasks, sorted(common), everything


def across_tasks_lines(exp: dict, name: str, figures: Path | None) -> list[str]:
    """Performance profiles of the final score over the tasks and seeds every arm has, and where every task
    has the same seeds for all arms, the aggregate table across tasks."""
    from rliable import metrics

    arms, tasks, seeds, everything = shared(exp, name)
    if not seeds:
        return []

    def matrix(arm: str, i: int) -> np.ndarray:  # (seeds x tasks); i: 0 final, 1 AUC
        cols = []
        for task in tasks:
            *final_auc, have = scores(exp, name, task, arm)
            cols.append([final_auc[i][have.index(s)] for s in seeds])
        return np.array(cols).T

    lines = [
        "## Performance profiles",
        "",
        f"![Performance profiles of the normalised final return]({name}/profile.png)",
        "",
        f"Performance profiles of the normalised final return over tasks {', '.join(tasks)}, seeds "
        f"{', '.join(map(str, seeds))} (what every arm has): at each threshold tau, the "
        "fraction of runs scoring above it, with 95% stratified bootstrap bands (rliable).",
        "",
    ]
    if figures is not None:
        profile_figure({a: matrix(a, 0) for a in arms}, figures / "profile.png")
    if not everything or len(tasks) < 2:
        return lines
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    mean = lambda x: np.array([metrics.aggregate_mean(x)])  # noqa: E731
    lines += [
        "## Aggregate across tasks",
        "",
        f"Over the {len(tasks)} tasks, seeds {', '.join(map(str, seeds))} on each, the bootstrap stratified by task:",
        "",
        "| arm | final: IQM [95% CI] | final: mean [95% CI] | AUC: IQM [95% CI] | AUC: mean [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for arm in arms:
        cells = []
        for i in (0, 1):
            for fn in (iqm, mean):
                cells.append(fmt_ci(*estimate(matrix(arm, i), fn)))
        lines.append(f"| {arm} | " + " | ".join(cells) + " |")
    lines.append("")
    for cand, base in comparisons(exp):
        if cand in arms and base in arms:
            for i, what in enumerate(("final", "AUC")):
                p = estimate((matrix(cand, i), matrix(base, i)), metrics.probability_of_improvement)
                lines.append(f"- P({cand} > {base}) across tasks, {what}: {fmt_ci(*p, '{:.2f}')}")
    return [*lines, ""]


def report_lines(name: str, figures: Path | None = None) -> list[str]:
    """The page; with `figures`, its PNGs rendered there too (linked as NAME/...)."""
    import matplotlib

    matplotlib.use("Agg")
    from rliable import metrics

    exp = load(name)
    np.random.seed(0)  # the figures' bootstraps: rliable draws from numpy's global state
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    lines = [
        f"# Experiment `{name}`",
        "",
        exp["about"],
        "",
        METRIC.format(reps=BOOTSTRAP_REPS),
        "",
        *([Q_ERROR_METRIC, ""] if any(t.get("metric") == "q_error" for t in exp["tasks"].values()) else []),
        f"Records: `{rel(RECORDS / name)}/`, one JSON file per run (every evaluation's returns, the config or "
        f"hyperparameters, the cost); regenerate this page and its figures with "
        f"`scripts/experiments/harness.py report {name}`.",
        "",
        cost_line(exp, name),
        "",
    ]
    if "tuning" in exp:
        lines += tuning_lines(exp, name)
    curves = []
    for task, t in exp["tasks"].items():
        q_error = t.get("metric") == "q_error"
        measure = (
            "mean |Q - Q*| over the action classes at every log interval (lower is better)"
            if q_error
            else f"greedy evaluation of {t['eval_episodes']} episodes every {t['eval_interval']:,} steps"
        )
        lines += [
            f"## {task}: {t['env']}, {t['steps']:,} steps, {measure}",
            "",
            f"Random {t['random']} ({t.get('random_from', 'uniform random actions, 200 episodes')}); "
            f"reference {t['reference']} ({t.get('reference_from', 'the experiment file')}).",
            "",
            f"| arm | seeds | final: IQM [95% CI] | AUC: IQM [95% CI] | final {'error' if q_error else 'return'} "
            "per seed | wall s (median) "
            "| env steps/s (median) | peak RSS MiB (median) | commits |",
            "|---|---:|---|---|---|---:|---:|---:|---|",
        ]
        if not any(scores(exp, name, task, arm)[2] for arm in t["arms"]):
            lines[-2:] = ["No records yet.", ""]
            continue
        per_arm = {}
        for arm in t["arms"]:
            final, auc, seeds = scores(exp, name, task, arm)
            if not seeds:
                continue
            per_arm[arm] = (final, auc)
            recs = [json.loads(record_path(name, task, arm, s).read_text()) for s in seeds]
            if tuned(exp, task, arm):
                check_tuned(exp, name, task, arm, dict(zip(seeds, recs, strict=True)))
            raw = ", ".join(
                f"{points(t, r)[-1][1]:.3g}" if t.get("metric") else f"{points(t, r)[-1][1]:.0f}" for r in recs
            )
            commits = ", ".join(sorted({provenance(r) for r in recs}))
            lines.append(
                f"| {arm} | {len(seeds)} | {fmt_ci(*estimate(final[:, None], iqm))} | "
                f"{fmt_ci(*estimate(auc[:, None], iqm))} | "
                f"{raw} | {median_of(recs, 'wall_s')} | {median_of(recs, 'env_steps_per_s')} | "
                f"{median_of(recs, 'peak_rss_mib')} | {commits} |"
            )
        lines.append("")
        for cand, base in comparisons(exp):
            if cand in per_arm and base in per_arm:
                for i, what in enumerate(("final", "AUC")):
                    x, y = per_arm[cand][i], per_arm[base][i]
                    p = estimate((x[:, None], y[:, None]), metrics.probability_of_improvement)
                    lines.append(f"- P({cand} > {base}), {what}: {fmt_ci(*p, '{:.2f}')}")
        if lines[-1]:
            lines.append("")
        if per_arm:
            lines += [
                f"![{task}: IQM of the normalised evaluation return]({name}/{task}-curve.png)",
                "",
                "The IQM over seeds of the normalised evaluation return at each evaluation step, with its "
                "95% stratified bootstrap band.",
                "",
            ]
            curves.append((task, list(per_arm)))
    lines += across_tasks_lines(exp, name, figures)
    if figures is not None:  # after the tables: their bootstrap draws stay those of earlier pages
        for task, arms in curves:
            curve_figure(exp, name, task, arms, figures / f"{task}-curve.png")
    return lines


def report_cmd(args: argparse.Namespace) -> int:
    out = args.out or ROOT / "docs" / "results" / f"{args.name}.md"
    lines = report_lines(args.name, out.parent / args.name)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines).rstrip() + "\n")
    print("\n".join(lines))
    return 0


def seed_list(seeds: list[int]) -> str:
    contiguous = seeds == list(range(seeds[0], seeds[-1] + 1))
    return f"{seeds[0]}-{seeds[-1]}" if contiguous and len(seeds) > 2 else ", ".join(map(str, seeds))


def headline_pair(entry: dict) -> tuple[np.ndarray, np.ndarray, list[int], list[str]] | None:
    """BT's and its base's normalised AUC (seeds x 1) on the seeds both have, those seeds and the commits
    (no seeds before both arms have a record of one); None where the experiment or its task is not there."""
    if not (DEFS / f"{entry['experiment']}.toml").exists():
        return None
    exp = load(entry["experiment"])
    if entry["task"] not in exp["tasks"]:
        return None
    have = {arm: scores(exp, entry["experiment"], entry["task"], arm) for arm in (entry["bt"], entry["base"])}
    seeds = sorted(set(have[entry["bt"]][2]) & set(have[entry["base"]][2]))
    bt, base = (
        np.array([[have[a][1][have[a][2].index(s)]] for s in seeds]).reshape(len(seeds), 1)
        for a in (entry["bt"], entry["base"])
    )
    commits = sorted(
        {
            provenance(json.loads(record_path(entry["experiment"], entry["task"], a, s).read_text()))
            for a in have
            for s in seeds
        }
    )
    return bt, base, seeds, commits


def planned_seeds(entry: dict) -> list[int]:
    """The evaluation seeds both arms of the headline entry are to run, sorted."""
    exp = load(entry["experiment"])
    return sorted(set.intersection(*(set(arm_seeds(exp, entry["task"], entry[a])) for a in ("bt", "base"))))


def headline_cells(bt: np.ndarray, base: np.ndarray) -> tuple[list[str], tuple[float, float, float]]:
    """base IQM, BT IQM, (IQM_bt - IQM_base) / |IQM_base| and P(BT > base), each with its 95% interval;
    and the relative improvement as numbers (estimate, low, high)."""
    from rliable import metrics

    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    relative = lambda x, y: (iqm(x) - iqm(y)) / np.abs(iqm(y))  # noqa: E731
    asked = (
        (base, iqm, "{:.3f}"),
        (bt, iqm, "{:.3f}"),
        ((bt, base), relative, "{:+.0%}"),
        ((bt, base), metrics.probability_of_improvement, "{:.2f}"),
    )
    found = [estimate(what, fn) for what, fn, _ in asked]
    est, ci = found[2]
    cells = [fmt_ci(*f, form) for f, (*_, form) in zip(found, asked, strict=True)]
    return cells, tuple(float(np.ravel(v)[0]) for v in (est, ci[0], ci[1]))


def verdict(rel: tuple[float, float, float]) -> str:
    """What the 95% interval of BT vs base says: a difference only where it excludes 0."""
    x, lo, hi = rel
    said = fmt_ci(x, (lo, hi), "{:+.0%}")
    if lo > 0:
        return f"BT above its base, {said}"
    if hi < 0:
        return f"BT below its base, {said}"
    return f"no difference shown, {said} (the interval holds 0)"


def against_paper(rel: tuple[float, float, float], paper: float) -> str:
    """Whether the family's interval holds the paper's figure, and whether that reproduces it."""
    _, lo, hi = rel
    if not lo <= paper <= hi:
        return f"the paper's {paper:+.0%} lies outside the interval: not reproduced on these tasks"
    if lo > 0:
        return f"the paper's {paper:+.0%} lies inside the interval, which excludes 0: consistent with it on these tasks"
    return f"the paper's {paper:+.0%} lies inside the interval, but so does 0: neither reproduced nor ruled out"


def headline_lines() -> list[str]:
    spec = tomllib.loads(HEADLINE.read_text())
    lines = [
        "## Headline: backtrack sampling against its base, the paper's eight tasks",
        "",
        "Each task is scored by its runs' normalised AUC: the mean of a run's evaluation means, as "
        "(x - random) / (reference - random) per task (each experiment's page defines them). Per task, on "
        "the seeds both arms have: the IQM over seeds of the base and of BT with 95% stratified bootstrap "
        "intervals; *BT vs base*, (IQM_BT - IQM_base) / |IQM_base|, with its bootstrap interval; "
        "P(BT > base), the probability of improvement. A task counts once both arms have all its evaluation "
        "seeds (until then its row says how many are in); a family's row aggregates the tasks that count, "
        "on the seeds they all share, beside the improvement the paper reports for the family. "
        f"Written by `scripts/experiments/harness.py headline` from the committed records and "
        f"scripts/experiments/headline.toml (rliable, {BOOTSTRAP_REPS} resamples from a fixed seed).",
        "",
        "Our BT formula is a reconstruction ([BACKTRACK.md](BACKTRACK.md)): the paper's main text, with its "
        "equations, is unavailable to us, so a gap to the paper's numbers may be ours.",
        "",
        "| task | base | BT | base: IQM [95% CI] | BT: IQM [95% CI] | BT vs base [95% CI] "
        "| P(BT > base) [95% CI] | seeds | commits | the paper |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    reading = [
        "",
        "**What it shows**, read off the intervals of *BT vs base* above (a difference only where the 95% "
        "interval excludes 0; the paper's figure reproduced only where the family's interval holds it and "
        "excludes 0):",
        "",
    ]
    for family in ("discrete", "continuous"):
        done, waiting, tasks = [], [], []
        for entry in (e for e in spec["tasks"] if e["family"] == family):
            pair = headline_pair(entry)
            page = ROOT / "docs" / "results" / f"{entry['experiment']}.md"
            label = f"[{entry['label']}](results/{page.name})" if pair and pair[2] and page.exists() else entry["label"]
            head = f"| {label} | {entry['base']} | {entry['bt']} |"
            if pair is None:
                lines.append(f"{head} not run yet | | | | | | |")
                waiting.append(entry["label"])
                continue
            planned = planned_seeds(entry)
            if pair[2] != planned:  # a task counts once both arms have every evaluation seed
                lines.append(f"{head} {len(pair[2])} of {len(planned)} seeds so far | | | | | | |")
                waiting.append(entry["label"])
                continue
            done.append(pair)
            bt, base, seeds, commits = pair
            cells, rel = headline_cells(bt, base)
            tasks.append(f"{entry['label']}: {verdict(rel)}")
            lines.append(f"{head} {' | '.join(cells)} | {seed_list(seeds)} | {', '.join(commits)} | |")
        n = sum(e["family"] == family for e in spec["tasks"])
        head = f"| **{family}: {len(done)} of {n} tasks** | | |"
        paper = f"{spec['paper'][family]:+.0%}"
        seeds = sorted(set.intersection(*(set(p[2]) for p in done))) if done else []
        missing = f" ({', '.join(waiting)}: not in yet)" if waiting else ""
        if not seeds:
            lines.append(f"{head} {'not run yet' if not done else 'no seeds in common'} | | | | | | {paper} |")
            reading.append(f"- **{family}**, {len(done)} of {n} tasks{missing}: nothing to read yet.")
            continue
        bt, base = (np.hstack([p[i][[p[2].index(s) for s in seeds]] for p in done]) for i in (0, 1))
        commits = sorted({c for p in done for c in p[3]})
        cells, rel = headline_cells(bt, base)
        lines.append(f"{head} {' | '.join(cells)} | {seed_list(seeds)} | {', '.join(commits)} | {paper} |")
        reading.append(
            f"- **{family}**, {len(done)} of {n} tasks{missing}: {verdict(rel)}; "
            f"{against_paper(rel, spec['paper'][family])}. Per task: {'; '.join(tasks)}."
        )
    return lines + reading


def index_lines() -> list[str]:
    """Every experiment file with how far its runs are, linking its page."""
    lines = [
        "## Experiments",
        "",
        "Every experiment of scripts/experiments/defs/, with how many of its runs have committed records "
        "(evaluation seeds; tuning seeds apart) and what those took on their own clocks. Each page holds "
        "its metric, seeds, commits, tables and figures; `make experiment NAME=...` runs what is missing.",
        "",
        "| experiment | what | evaluation runs | tuning runs | wall time | commits |",
        "|---|---|---:|---:|---:|---|",
    ]
    for d in sorted(DEFS.glob("*.toml")):
        name, exp = d.stem, load(d.stem)
        evals = [record_path(name, *r) for r in runs(exp)]
        tuning = [tuning_path(name, exp, *r) for r in tuning_runs(exp)] if "tuning" in exp else []
        recs = [json.loads(p.read_text()) for p in evals + tuning if p.exists()]
        page = ROOT / "docs" / "results" / f"{name}.md"
        label = f"[{name}](results/{name}.md)" if page.exists() and recs else name
        done = lambda paths: f"{sum(p.exists() for p in paths)} of {len(paths)}" if paths else "none"  # noqa: E731
        wall = f"{sum(r['wall_s'] for r in recs) / 3600:.1f} h" if recs else ""
        commits = ", ".join(sorted({provenance(r) for r in recs}))
        about = exp["about"].replace("|", "\\|")
        lines.append(f"| {label} | {about} | {done(evals)} | {done(tuning)} | {wall} | {commits} |")
    return lines


def headline_cmd(args: argparse.Namespace) -> int:
    """Rewrite the blocks between MARKERS (the headline) and INDEX_MARKERS
    (the experiments' index) in docs/RESULTS.md (or --file)."""
    path = args.file or RESULTS_MD
    text = path.read_text()
    for markers, lines in ((MARKERS, headline_lines()), (INDEX_MARKERS, index_lines())):
        begin, end = (text.find(m) for m in markers)
        if begin < 0 or end < begin:
            raise SystemExit(f"{path}: no {markers[0]} ... {markers[1]} block")
        block = "\n".join([markers[0], *lines, markers[1]])
        text = text[:begin] + block + text[end + len(markers[1]) :]
        print(block)
    path.write_text(text)
    return 0


def random_cmd(args: argparse.Namespace) -> int:
    # Built as the server builds it, so the project's tasks and dm_control ids resolve too.
    from env_server import catalog

    entry = catalog.Catalog().get(args.env_id)
    env = entry.make(entry.validate_kwargs(json.loads(args.kwargs)), catalog.ObservationConfig())
    env.action_space.seed(12345)
    returns = []
    for i in range(args.episodes):
        env.reset(seed=10_000 + i)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total, done = total + float(r), term or trunc
        returns.append(total)
    print(
        f"{args.env_id}: uniform random actions, {args.episodes} episodes: "
        f"mean {np.mean(returns):.1f}, std {np.std(returns):.1f}"
    )
    return 0


def main() -> int:
    global DEFS, RECORDS
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--defs", type=Path, default=DEFS, help="the experiment files' folder (default: %(default)s)")
    ap.add_argument("--records", type=Path, default=RECORDS, help="the records' folder (default: %(default)s)")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="train the runs whose records are missing")
    r.add_argument("name")
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--agent", type=Path, default=Path(os.environ.get("AGENT_BIN", ROOT / "target/release/agent")))
    r.add_argument(
        "--sb3-python",
        type=Path,
        default=Path(os.environ.get("SB3_PYTHON", ROOT / ".venv-sb3/bin/python")),
        help="interpreter of scripts/sb3/requirements.txt's environment (default: $SB3_PYTHON or "
        ".venv-sb3/bin/python); SB3 arms are skipped without it",
    )
    r.set_defaults(fn=run_cmd)
    p = sub.add_parser("report", help="the tables and intervals from the committed records alone")
    p.add_argument("name")
    p.add_argument("--out", type=Path, help="default docs/results/NAME.md")
    p.set_defaults(fn=report_cmd)
    h = sub.add_parser("headline", help="the headline and the index of docs/RESULTS.md, from the records")
    h.add_argument("--file", type=Path, help="default docs/RESULTS.md")
    h.set_defaults(fn=headline_cmd)
    q = sub.add_parser("random", help="a uniform-action policy's mean return")
    q.add_argument("env_id")
    q.add_argument("--episodes", type=int, default=200)
    q.add_argument("--kwargs", default="{}", help="the env's kwargs as JSON, as an arm's env_kwargs")
    q.set_defaults(fn=random_cmd)
    args = ap.parse_args()
    DEFS, RECORDS = args.defs, args.records
    os.environ.setdefault("ENV_SERVER_PYTHON", str(ROOT / ".venv" / "bin" / "python"))
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
