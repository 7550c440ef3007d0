"""What K actors cost in learning: BT DQN on CartPole-v1 with 16 actors
against 1, with the tuned learner run per vector step (`train` as it stands:
1/16 of the updates per transition) and per transition (`train_freq` / 16),
over the same seeds and eval protocol as `returns.py cartpole`.

The K = 1 rows are `returns.py cartpole`'s BT DQN runs; run that first.
Writes the "actors" section of docs/EARLIER_RESULTS.md and docs/results/actors.png.

    .venv/bin/python scripts/experiments/actors.py [--seeds 0 1 2] [--jobs 2]
    .venv/bin/python scripts/experiments/actors.py --no-run
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import returns  # noqa: E402
import sweep  # noqa: E402
from sweep import Run  # noqa: E402

ALGO = "bt-dqn"
TASK = returns.TASKS["cartpole"]
K = 16
#: The tuned CartPole learner's `train_freq` (vector steps) at K = 1.
TRAIN_FREQ = 256
SCRIPT = "scripts/experiments/actors.py"
DEFAULT_OUT = Path("/tmp/bt-experiments")


@dataclass(frozen=True)
class Setting:
    name: str
    about: str
    actors: int
    train_freq: int
    steps: int

    @property
    def eval_interval(self) -> int:
        """The CartPole experiment's, scaled with the budget."""
        return TASK.eval_interval * self.steps // TASK.steps


SETTINGS = (
    Setting("k1", "1 actor (the CartPole experiment's runs)", 1, TRAIN_FREQ, TASK.steps),
    Setting(
        "k16-round",
        f"{K} actors, updates per vector step as at K = 1 (1/{K} per transition)",
        K,
        TRAIN_FREQ,
        TASK.steps,
    ),
    Setting(
        "k16-round-long",
        f"{K} actors, per vector step, {K}x the steps (the updates of K = 1)",
        K,
        TRAIN_FREQ,
        K * TASK.steps,
    ),
    Setting(
        "k16-step",
        f"{K} actors, `train_freq` {TRAIN_FREQ // K}: the updates per transition of K = 1",
        K,
        TRAIN_FREQ // K,
        TASK.steps,
    ),
)


def runs(setting: Setting, seeds: list[int], out: Path) -> tuple[list[Run], Path]:
    """The setting's runs and the folder they live under."""
    if setting.actors == 1:
        return [
            Run(ALGO, TASK.env, s, TASK.steps, "", None, returns.sets_for(TASK, TASK.steps)) for s in seeds
        ], out / "cartpole"
    sets = (
        f"eval_episodes={TASK.eval_episodes}",
        f"eval_interval={setting.eval_interval}",
        f"actors={setting.actors}",
        f"train_freq={setting.train_freq}",
    )
    return [Run(ALGO, TASK.env, s, setting.steps, setting.name, None, sets) for s in seeds], out / "cartpole-actors"


def scores(path: Path) -> dict:
    evals = {st: r["mean_return"] for st, r in sweep.by_step(path, "eval").items()}
    steps = sorted(evals)
    done = json.loads((path / sweep.DONE_MARKER).read_text())
    return {
        "evals": evals,
        "reach": next((st for st in steps if evals[st] >= TASK.threshold), None),
        "final": evals[steps[-1]],
        "updates": final_state(path)["updates"],
        "wall_s": done["wall_s"],
    }


def final_state(path: Path) -> dict:
    return json.loads((sweep.latest_checkpoint(path) / "state.json").read_text())


def plot(done: dict[str, list[dict]]) -> Path:
    fig, ax = plt.subplots(figsize=(8, 6))
    for setting, color in zip(SETTINGS, ("tab:green", "tab:red", "tab:orange", "tab:blue")):
        sc = done.get(setting.name)
        if not sc:
            continue
        # K copies overshoot an eval mark by up to K - 1 steps: snap to the marks.
        grid = setting.eval_interval
        evals = [{round(st / grid) * grid: r for st, r in s["evals"].items()} for s in sc]
        steps = sorted(set.intersection(*(set(e) for e in evals)))
        mean = [statistics.fmean(e[st] for e in evals) for st in steps]
        sd = [statistics.stdev([e[st] for e in evals]) if len(evals) > 1 else 0.0 for st in steps]
        ax.plot(steps, mean, color=color, label=f"{setting.name}: {setting.about}")
        ax.fill_between(
            steps, [m - d for m, d in zip(mean, sd)], [m + d for m, d in zip(mean, sd)], color=color, alpha=0.15
        )
    ax.axhline(TASK.threshold, color="grey", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("env steps (all actors)")
    ax.set_ylabel(f"greedy eval return ({TASK.eval_episodes} episodes)")
    ax.set_ylim(*TASK.ylim)
    ax.set_title(f"BT DQN on CartPole-v1, 1 vs {K} actors (mean ± std over seeds)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)
    return sweep.save_figure(fig, "actors", dpi=110)


def report(args) -> None:
    done = {}
    for setting in SETTINGS:
        rs, folder = runs(setting, args.seeds, args.out)
        done[setting.name] = [scores(r.path(folder)) for r in rs if sweep.is_complete(r, folder)]
    png = plot(done)
    L = [
        "## K actors: what 16 actors cost in learning",
        "",
        f"BT DQN on CartPole-v1 with the tuned defaults, seeds {' '.join(map(str, args.seeds))}, greedy "
        f"evaluation ({TASK.eval_episodes} episodes) every {TASK.eval_interval:,} steps ({K}x that for "
        f"the {K}x longer runs). `train_freq` counts vector steps (one step of every actor), so {K} "
        f"actors at the tuned `train_freq` {TRAIN_FREQ} do 1/{K} of the updates per transition; "
        f"`train_freq` {TRAIN_FREQ // K} keeps K = 1's. Wall time: each run's, beside other jobs on "
        "the same 2 cores, so only a rough guide.",
        "",
        f"- Reproduce: `.venv/bin/python {SCRIPT} --seeds {' '.join(map(str, args.seeds))} --jobs 2` "
        "after `returns.py cartpole`.",
        f"- Machine: {sweep.machine_line()}. Commit: {sweep.git_commit()}.",
        "",
        f"![1 vs {K} actors]({png.relative_to(sweep.DOCS)})",
        "",
        "| run | setting | env steps | learner updates | seeds reaching 475 | median steps to 475 "
        "| return at the end | wall time (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for setting in SETTINGS:
        sc = done[setting.name]
        if not sc:
            L.append(f"| {setting.name} | {setting.about} | {setting.steps:,} | (no runs) | | | | |")
            continue
        reach = {i: s["reach"] for i, s in enumerate(sc)}
        L.append(
            f"| {setting.name} | {setting.about} | {setting.steps:,} "
            f"| {statistics.fmean(s['updates'] for s in sc):,.0f} "
            f"| {sum(v is not None for v in reach.values())} of {len(sc)} "
            f"| {returns.fmt_steps(returns.median_steps(reach))} | {returns.ms([s['final'] for s in sc])} "
            f"| {statistics.median(s['wall_s'] for s in sc):.0f} |"
        )
    sweep.write_section("actors", SCRIPT, L)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-run", action="store_true")
    args = ap.parse_args()
    if not args.no_run:
        todo = [r for s in SETTINGS[1:] for r in runs(s, args.seeds, args.out)[0]]
        todo.sort(key=lambda r: r.seed)
        sweep.run_all(todo, args.out / "cartpole-actors", args.jobs)
    report(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
