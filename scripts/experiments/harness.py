#!/usr/bin/env python3
"""Experiments as data, runs as raw records, statistics with rliable.

An experiment is a TOML file in scripts/experiments/defs/ (its name is the
file's stem): tasks (env, budget, evaluation schedule, the normalising
`random` and `reference` scores), each with arms (the `agent train` flags
that make the arm), the evaluation seeds and any tuning seeds (never the
same), and `[compare]`: which arm is a candidate against which base.

    .venv/bin/python scripts/experiments/harness.py run NAME [--jobs 2] [--agent PATH]
    .venv/bin/python scripts/experiments/harness.py report NAME
    .venv/bin/python scripts/experiments/harness.py random ENV_ID [--episodes 200]

`run` trains every (task, arm, seed) whose record is missing (so it
resumes a cut-short experiment) and writes each finished run's record at
once: docs/results/runs/NAME/TASK-ARM-seedS.json, a few kilobytes (the
evaluation points with every episode's return, the wall time and its
breakdown, the agent's `--version` (its commit), the SHA-256 of the
resolved config and the config itself). `report` reads only those records:
per task and arm the final greedy return and the area under the evaluation
curve (the mean of the evaluation means over the run: sample efficiency),
both normalised as (x - random) / (reference - random); the interquartile
mean over seeds with a stratified bootstrap 95% interval, and the
probability that the candidate beats its base with its interval
(rliable). It prints Markdown and writes it to docs/results/NAME.md.
`random` measures a uniform-action policy's mean return on a gymnasium env.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DEFS = Path(__file__).resolve().parent / "defs"
RECORDS = ROOT / "docs" / "results" / "runs"
BOOTSTRAP_REPS = 2_000


def load(name: str) -> dict:
    exp = tomllib.loads((DEFS / f"{name}.toml").read_text())
    overlap = set(exp.get("tuning_seeds", [])) & set(exp["eval_seeds"])
    if overlap:
        raise SystemExit(f"{name}: seeds {sorted(overlap)} are both tuning and evaluation seeds")
    return exp


def record_path(name: str, task: str, arm: str, seed: int) -> Path:
    return RECORDS / name / f"{task}-{arm}-seed{seed}.json"


def runs(exp: dict) -> list[tuple[str, str, int]]:
    """Seed by seed, every arm of a seed together: a cut-short experiment
    still compares its arms on the seeds it reached."""
    out = []
    for task, t in exp["tasks"].items():
        for s in t.get("seeds", exp["eval_seeds"]):
            out += [(task, arm, s) for arm in t["arms"]]
    return out


def train(agent: Path, name: str, exp: dict, task: str, arm: str, seed: int) -> Path:
    t = exp["tasks"][task]
    with tempfile.TemporaryDirectory(prefix=f"exp-{name}-") as tmp:
        run = Path(tmp) / "run"
        cmd = [str(agent), "train", "--env", t["env"], "--steps", str(t["steps"]), "--seed", str(seed),
               "--run-dir", str(run), "--set", f"eval_interval={t['eval_interval']}",
               "--set", f"eval_episodes={t['eval_episodes']}", *t["arms"][arm]]
        log = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "RUST_LOG": "warn"})
        if log.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{log.stderr[-2000:]}")
        lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
        config = (run / "config.toml").read_text()
    version = subprocess.run([str(agent), "--version"], capture_output=True, text=True).stdout.strip()
    timing = next(l for l in lines if l["kind"] == "timing")
    record = {
        "experiment": name, "task": task, "arm": arm, "seed": seed, "env": t["env"], "steps": t["steps"],
        "agent": version, "command": cmd[1:3] + [c for c in cmd[3:] if not c.startswith(tmp)],
        "config_sha256": hashlib.sha256(config.encode()).hexdigest(), "config": config,
        "evals": [{"step": l["step"], "mean": l["mean_return"], "returns": l.get("returns"),
                   "success_rate": l.get("success_rate")} for l in lines if l["kind"] == "eval"],
        "wall_s": timing["wall_s"], "timing": timing,
    }
    path = record_path(name, task, arm, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    return path


def run_cmd(args: argparse.Namespace) -> int:
    exp = load(args.name)
    todo = [r for r in runs(exp) if not record_path(args.name, *r).exists()]
    print(f"{args.name}: {len(todo)} of {len(runs(exp))} runs to do", flush=True)

    def one(r: tuple[str, str, int]) -> None:
        path = train(args.agent, args.name, exp, *r)
        print(f"done {path.relative_to(ROOT)}", flush=True)

    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(one, todo))
    return 0


def scores(exp: dict, name: str, task: str, arm: str) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Per seed: the normalised final return and area under the curve."""
    t = exp["tasks"][task]
    lo, hi = t["random"], t["reference"]
    final, auc, seeds = [], [], []
    for s in t.get("seeds", exp["eval_seeds"]):
        path = record_path(name, task, arm, s)
        if not path.exists():
            continue
        rec = json.loads(path.read_text())
        means = [e["mean"] for e in rec["evals"]]
        final.append((means[-1] - lo) / (hi - lo))
        auc.append((float(np.mean(means)) - lo) / (hi - lo))
        seeds.append(s)
    return np.array(final), np.array(auc), seeds


def report_lines(name: str) -> list[str]:
    from rliable import library as rly
    from rliable import metrics

    exp = load(name)
    np.random.seed(0)  # arch's bootstrap also draws from numpy's global state
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    lines = [f"# Experiment `{name}`", "", exp["about"], "",
             f"Records: `docs/results/runs/{name}/`; regenerate with "
             f"`scripts/experiments/harness.py report {name}`. Scores are normalised per task, "
             "(x - random) / (reference - random); IQM over seeds with a stratified bootstrap 95% interval "
             f"({BOOTSTRAP_REPS} resamples from a fixed seed, rliable).", ""]
    for task, t in exp["tasks"].items():
        lines += [f"## {task}: {t['env']}, {t['steps']:,} steps, greedy evaluation of {t['eval_episodes']} "
                  f"episodes every {t['eval_interval']:,} steps (random {t['random']}, reference {t['reference']})", "",
                  "| arm | seeds | final: IQM [95% CI] | AUC: IQM [95% CI] | final return per seed | wall s (median) | commits |",
                  "|---|---:|---|---|---|---:|---|"]
        per_arm = {}
        for arm in t["arms"]:
            final, auc, seeds = scores(exp, name, task, arm)
            if not seeds:
                continue
            per_arm[arm] = (final, auc)
            recs = [json.loads(record_path(name, task, arm, s).read_text()) for s in seeds]
            est, ci = rly.get_interval_estimates({"f": final[:, None], "a": auc[:, None]}, iqm, reps=BOOTSTRAP_REPS,
                                                 random_state=np.random.RandomState(0))
            raw = ", ".join(f"{r['evals'][-1]['mean']:.0f}" for r in recs)
            wall = np.median([r["wall_s"] for r in recs])
            commits = ", ".join(sorted({r["agent"].split("commit ")[-1].rstrip(")") for r in recs}))
            lines.append(f"| {arm} | {len(seeds)} | {est['f'][0]:.3f} [{ci['f'][0][0]:.3f}, {ci['f'][1][0]:.3f}] | "
                         f"{est['a'][0]:.3f} [{ci['a'][0][0]:.3f}, {ci['a'][1][0]:.3f}] | {raw} | {wall:.0f} | {commits} |")
        lines.append("")
        for cand, base in exp.get("compare", {}).items():
            if cand in per_arm and base in per_arm:
                for i, what in enumerate(("final", "AUC")):
                    x, y = per_arm[cand][i], per_arm[base][i]
                    est, ci = rly.get_interval_estimates({"p": (x[:, None], y[:, None])},
                                                         metrics.probability_of_improvement, reps=BOOTSTRAP_REPS,
                                                         random_state=np.random.RandomState(0))
                    p, (lo, hi) = float(np.ravel(est["p"])[0]), np.ravel(ci["p"])[:2]
                    lines.append(f"- P({cand} > {base}), {what}: {p:.2f} [{lo:.2f}, {hi:.2f}]")
        lines.append("")
    return lines


def report_cmd(args: argparse.Namespace) -> int:
    lines = report_lines(args.name)
    out = args.out or ROOT / "docs" / "results" / f"{args.name}.md"
    out.write_text("\n".join(lines).rstrip() + "\n")
    print("\n".join(lines))
    return 0


def random_cmd(args: argparse.Namespace) -> int:
    import gymnasium as gym

    env = gym.make(args.env_id)
    env.action_space.seed(12345)
    returns = []
    for i in range(args.episodes):
        env.reset(seed=10_000 + i)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total, done = total + float(r), term or trunc
        returns.append(total)
    print(f"{args.env_id}: uniform random actions, {args.episodes} episodes: "
          f"mean {np.mean(returns):.1f}, std {np.std(returns):.1f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="train the runs whose records are missing")
    r.add_argument("name")
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--agent", type=Path, default=Path(os.environ.get("AGENT_BIN", ROOT / "target/release/agent")))
    r.set_defaults(fn=run_cmd)
    p = sub.add_parser("report", help="the tables and intervals from the committed records alone")
    p.add_argument("name")
    p.add_argument("--out", type=Path, help="default docs/results/NAME.md")
    p.set_defaults(fn=report_cmd)
    q = sub.add_parser("random", help="a uniform-action policy's mean return")
    q.add_argument("env_id")
    q.add_argument("--episodes", type=int, default=200)
    q.set_defaults(fn=random_cmd)
    args = ap.parse_args()
    os.environ.setdefault("ENV_SERVER_PYTHON", str(ROOT / ".venv" / "bin" / "python"))
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
