"""Greedy evaluation return (and success rate, where the env reports one)
against environment steps over several seeds: DQN, PER DQN and BT DQN on
CartPole-v1 and LunarLander-v3; DDPG, BT DDPG, TD3 and BT TD3 on Pendulum-v1,
the Robot 2D arm, dm_control reacher/easy and BipedalWalker-v3, with the tuned
per-env defaults `agent train` picks; BT DQN and BT DDPG on the project's grasp
task from pixels, and DDPG, BT DDPG, TD3 and BT TD3 on it from the state (the
`robotic-grasping` preset with the task's `--set`s).

Runs `agent train` for every algorithm x seed (complete runs are skipped, so an
interrupted sweep resumes), then aggregates the eval curves and writes

    docs/EARLIER_RESULTS.md                     (the task's section)
    docs/results/<task>.png             (mean +- std over seeds, and steps to the threshold)
    docs/results/<task>-<algo>.toml     (one resolved config per algorithm)

Usage (from the repository root):

    .venv/bin/python scripts/experiments/returns.py cartpole
    .venv/bin/python scripts/experiments/returns.py lunarlander --seeds 0 1 2 --jobs 2
    .venv/bin/python scripts/experiments/returns.py cartpole --no-run          # aggregate only
    .venv/bin/python scripts/experiments/returns.py cartpole --max-minutes 30  # start no run after 30 min
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import shlex
import shutil
import statistics
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import sweep
from sweep import Run

DISCRETE = ("dqn", "per-dqn", "bt-dqn")
CONTINUOUS = ("ddpg", "bt-ddpg", "td3", "bt-td3")
SAC = ("td3", "sac", "bt-sac")
LABELS = {
    "dqn": "DQN (uniform)",
    "per-dqn": "PER DQN",
    "bt-dqn": "BT DQN",
    "ddpg": "DDPG",
    "bt-ddpg": "BT DDPG",
    "td3": "TD3",
    "bt-td3": "BT TD3",
    "sac": "SAC",
    "bt-sac": "BT SAC",
}
COLORS = {
    "dqn": "tab:blue",
    "per-dqn": "tab:orange",
    "bt-dqn": "tab:green",
    "ddpg": "tab:blue",
    "bt-ddpg": "tab:green",
    "td3": "tab:purple",
    "bt-td3": "tab:olive",
    "sac": "tab:red",
    "bt-sac": "tab:brown",
}
#: (BT algorithm, its base algorithm): the comparisons the reading makes.
PAIRS = (("bt-dqn", "dqn"), ("bt-ddpg", "ddpg"), ("bt-td3", "td3"), ("bt-sac", "sac"))
SCRIPT = "scripts/experiments/returns.py"


@dataclass(frozen=True)
class Task:
    env: str
    steps: int
    eval_interval: int
    eval_episodes: int
    #: The return the target names, and what it is.
    threshold: float
    target: str
    #: Steps at which the report tabulates the return.
    marks: tuple[int, ...]
    ylim: tuple[float, float]
    #: If set, epsilon anneals over this many steps whatever the budget.
    explore_steps: int | None = None
    algos: tuple[str, ...] = DISCRETE
    #: The env reports info["is_success"]: plot and tabulate the eval success rate too.
    success: bool = False
    preset: str | None = None
    #: `--set`s of every run of the task, beside the eval protocol's.
    sets: tuple[str, ...] = ()
    #: What sets this task apart from another on the same env and algos, for its heading.
    variant: str = ""
    #: Reading lines written by hand: where the investigation notes behind the section are.
    notes: tuple[str, ...] = ()


#: Reading lines pointing at docs/notes/ (the investigations behind a section).
NOTE_PIXEL_AC = (
    "- How this config was found (saturated actors, dead heads, DrQ-v2's recipe, the penalty "
    "on z) and each seed's actor: [notes/pixel-actor-critic.md](notes/pixel-actor-critic.md)."
)

#: The light grasp configuration of docs/notes/pixel-grasping.md, from the state or from pixels.
GRASP_LIGHT = ("batch_size=32", "buffer_size=50000")
GRASP_SETS = ("pixel_size=64", *GRASP_LIGHT, "env_kwargs={ observe_block = false, block_range = 0.05 }")
#: BT DDPG from pixels: Table VI's heads die or saturate on the conv features
#: within the first thousand updates (docs/notes/pixel-actor-critic.md, "Dead heads"): the actor
#: on the critic's encoder, normalised heads and DrQ-v2's shift, slower actor
#: and wide early noise.
GRASP_DDPG = Task(
    "RobotGrasp-v0",
    40_000,
    5_000,
    10,
    -10.0,
    "success rate against steps for BT DDPG (continuous actions) from pixels (the threshold, -10, "
    "is ours: a grasp and lift within about 15 of the 50 steps).",
    (20_000, 40_000),
    (-50.0, 0.0),
    algos=("bt-ddpg",),
    success=True,
    preset="robotic-grasping",
    sets=GRASP_SETS
    + (
        "shared_encoder=true",
        "head_norm=true",
        "random_shift=4",
        "actor_lr=1e-4",
        "noise_sigma=1.0",
        "noise_sigma_final=0.1",
        "noise_fraction=0.25",
    ),
    notes=(NOTE_PIXEL_AC,),
)

TASKS = {
    "cartpole": Task(
        "CartPole-v1",
        50_000,
        2_500,
        20,
        475.0,
        "BT DQN reaches a mean evaluation return of 475 within 50,000 steps in most seeds, "
        "and in fewer steps than DQN.",
        (25_000, 50_000),
        (0.0, 520.0),
    ),
    "lunarlander": Task(
        "LunarLander-v3",
        300_000,
        20_000,
        10,
        200.0,
        "the return at 100,000 and 300,000 steps for the three (Stable-Baselines3's tuned DQN is "
        'reported at 154 at 100,000 steps; 200 is "solved").',
        (100_000, 200_000, 300_000),
        (-400.0, 320.0),
        # Explore over the first 12,000 steps whatever the budget, as the tuned
        # 100,000-step config does (eps_fraction 0.12), so that the return at
        # 100,000 steps of a longer run compares with SB3's 100,000-step figure.
        explore_steps=12_000,
    ),
    "pendulum": Task(
        "Pendulum-v1",
        20_000,
        1_000,
        10,
        -200.0,
        "DDPG, BT DDPG, TD3 and BT TD3 reach a mean return above -200 within 20,000 steps, with the "
        "defaults `train --algo bt-ddpg --env Pendulum-v1 --steps 20000` picks.",
        (10_000, 20_000),
        (-1700.0, 0.0),
        algos=CONTINUOUS,
    ),
    # SAC and BT SAC beside TD3, all with the same tuned Pendulum-v1 defaults.
    "pendulum-sac": Task(
        "Pendulum-v1",
        20_000,
        1_000,
        10,
        -200.0,
        "SAC and BT SAC against TD3 from the same harness (5 seeds, 20,000 steps, the tuned "
        "`Pendulum-v1` defaults; SAC's own settings are Stable-Baselines3's).",
        (10_000, 20_000),
        (-1700.0, 0.0),
        algos=SAC,
    ),
    "robot2d": Task(
        "Robot2DReach-v0",
        50_000,
        2_500,
        10,
        -4.0,
        "success rate and return against steps for DDPG vs BT DDPG (the threshold, -4, is a mean "
        "fingertip distance under 4 cm over the 100-step episode; success is ending within 1 cm).",
        (25_000, 50_000),
        (-20.0, 0.0),
        algos=("ddpg", "bt-ddpg"),
        success=True,
        notes=(
            "- How the `Robot2DReach-v0` defaults were tuned (DDPG, seed 0): "
            "[notes/robot2d-tuning.md](notes/robot2d-tuning.md).",
        ),
    ),
    "reacher": Task(
        "dm_control/reacher/easy",
        100_000,
        10_000,
        10,
        900.0,
        "the return at 100,000 steps for DDPG, BT DDPG, TD3 and BT TD3 (1,000-step episodes, reward "
        "1 per step in the target; the threshold, 900, is ours).",
        (50_000, 100_000),
        (0.0, 1000.0),
        algos=CONTINUOUS,
    ),
    "bipedal": Task(
        "BipedalWalker-v3",
        300_000,
        20_000,
        5,
        300.0,
        "the return at 300,000 steps, as far as the machine allows (Stable-Baselines3's tuned TD3 is "
        'reported at 306 after 1,000,000 steps and DDPG at 198; 300 is "solved").',
        (100_000, 200_000, 300_000),
        (-200.0, 350.0),
        algos=CONTINUOUS,
        notes=(
            "- Episodes that end in a fall, what BT draws from them, and the actors: "
            "[notes/backtrack-truncation.md](notes/backtrack-truncation.md).",
        ),
    ),
    # SAC and BT SAC at the budget the bipedal section's TD3 runs have.
    "bipedal-sac": Task(
        "BipedalWalker-v3",
        100_000,
        20_000,
        5,
        300.0,
        "SAC and BT SAC at the 100,000 steps the TD3 runs above had, with the same tuned "
        '`BipedalWalker-v3` defaults (300 is "solved").',
        (60_000, 100_000),
        (-200.0, 350.0),
        algos=("sac", "bt-sac"),
    ),
    # The project's grasp task from 64x64 RGB frames beside the gripper's
    # 4-vector, the block within 5 cm of the centre: the light configuration
    # of docs/notes/pixel-grasping.md ("Can it learn here?"); 42x42 cannot locate the block.
    "grasp-dqn": Task(
        "RobotGraspDiscrete-v0",
        40_000,
        5_000,
        10,
        -10.0,
        "success rate against steps for BT DQN (discrete actions) from pixels (the threshold, -10, "
        "is ours: a grasp and lift within about 15 of the 50 steps).",
        (20_000, 40_000),
        (-50.0, 0.0),
        algos=("bt-dqn",),
        success=True,
        preset="robotic-grasping",
        sets=GRASP_SETS + ("eps_fraction=0.2", "eps_end=0.05"),
        notes=(
            "- The probes before this sweep (42 x 42 against 64 x 64 frames, the reward's loophole): "
            "[notes/pixel-grasping.md](notes/pixel-grasping.md).",
        ),
    ),
    "grasp-ddpg": GRASP_DDPG,
    # The same with a light penalty on the actor's pre-tanh outputs, against
    # the tanh saturating at a corner of the box (docs/notes/pixel-actor-critic.md, "Bang-bang actors").
    "grasp-ddpg-l2": replace(GRASP_DDPG, sets=GRASP_DDPG.sets + ("action_l2=0.01",), variant="action_l2 = 0.01"),
    # The same task from the state (block position observed), where a run
    # takes minutes: BT beside its base algorithm on a task whose episodes terminate.
    "grasp-state": Task(
        "RobotGrasp-v0",
        40_000,
        5_000,
        10,
        -10.0,
        "(ours, beside the pixel runs) success rate against steps for DDPG, BT DDPG, TD3 and "
        "BT TD3 from the state: the 10-vector with the block's position.",
        (20_000, 40_000),
        (-50.0, 0.0),
        algos=CONTINUOUS,
        success=True,
        preset="robotic-grasping",
        sets=("observation=state", *GRASP_LIGHT, "env_kwargs={ observe_block = true, block_range = 0.05 }"),
        notes=(
            "- BT against its base where episodes end in success, and the policies the seeds end at: "
            '[notes/backtrack-truncation.md](notes/backtrack-truncation.md), "BT against its base on a '
            'task that terminates".',
        ),
    ),
}


def sets_for(task: Task, steps: int) -> tuple[str, ...]:
    sets = (f"eval_episodes={task.eval_episodes}", f"eval_interval={task.eval_interval}", *task.sets)
    if task.explore_steps:
        sets += (f"eps_fraction={task.explore_steps / steps}",)
    return sets


def runs_for(task: Task, args) -> list[Run]:
    sets = sets_for(task, args.steps)
    return [Run(a, task.env, s, args.steps, preset=task.preset, sets=sets) for s in args.seeds for a in args.algos]


# --------------------------------------------------------------------------- aggregation


def aggregate(task: Task, args) -> dict:
    runs: dict[str, dict[int, dict[int, float]]] = {a: {} for a in args.algos}
    success: dict[str, dict[int, dict[int, float]]] = {a: {} for a in args.algos}
    markers = []
    ends = [0, 0]  # training episodes that terminated, all training episodes
    for run in runs_for(task, args):
        if not sweep.is_complete(run, args.out):
            continue
        episodes = sweep.records(run.path(args.out), "episode")
        ends[0] += sum(bool(e["terminated"]) for e in episodes)
        ends[1] += len(episodes)
        evals = sweep.by_step(run.path(args.out), "eval")
        if args.steps not in evals:
            continue
        runs[run.algo][run.seed] = {st: r["mean_return"] for st, r in evals.items()}
        if task.success:
            success[run.algo][run.seed] = {st: r["success_rate"] for st, r in evals.items()}
        markers.append(sweep.marker(run, args.out))
    reach = {
        a: {s: next((st for st in sorted(e) if e[st] >= task.threshold), None) for s, e in by_seed.items()}
        for a, by_seed in runs.items()
    }
    return {
        "runs": runs,
        "curves": curves_of(runs),
        "reach": reach,
        "markers": markers,
        "success": success,
        "success_curves": curves_of(success),
        "ends": ends,
    }


def curves_of(runs: dict[str, dict[int, dict[int, float]]]) -> dict[str, list[tuple]]:
    """algo -> [(step, mean, sd)] over the seeds, at the steps every seed has."""
    curves = {}
    for algo, by_seed in runs.items():
        steps = sorted(set.intersection(*(set(e) for e in by_seed.values()))) if by_seed else []
        curves[algo] = [(st, *mean_sd([by_seed[s][st] for s in sorted(by_seed)])) for st in steps]
    return curves


def mean_sd(vals: list[float]) -> tuple[float, float]:
    return statistics.fmean(vals), (statistics.stdev(vals) if len(vals) > 1 else 0.0)


def median_steps(reach: dict[int, int | None]) -> float | None:
    """Median steps-to-threshold over seeds, a seed that never reached it
    counting as infinitely many (None if the median itself is "not reached")."""
    vals = sorted(math.inf if v is None else v for v in reach.values())
    if not vals:
        return None
    m = statistics.median(vals)
    return None if math.isinf(m) else m


def fmt_steps(v) -> str:
    return "not reached" if v is None else f"{int(v):,}"


def _inf(v):
    return math.inf if v is None else v


# --------------------------------------------------------------------------- plot


def plot(name: str, task: Task, agg: dict, args) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if task.success else 2
    fig, axes = plt.subplots(
        1, panels, figsize=(12 + 4 * (panels - 2), 5.8), dpi=130, gridspec_kw={"width_ratios": [3.2, 1, 2.2][:panels]}
    )
    ax, ax2 = axes[0], axes[1]
    lo, hi = task.ylim

    def bands(axis, curves, lo, hi, label):
        for algo in args.algos:
            rows = curves[algo]
            if not rows:
                continue
            x, m, sd = zip(*rows)
            axis.plot(x, m, color=COLORS[algo], lw=2, marker="o", ms=3, label=label(algo))
            axis.fill_between(
                x,
                [max(lo, a - b) for a, b in zip(m, sd)],
                [min(hi, a + b) for a, b in zip(m, sd)],
                color=COLORS[algo],
                alpha=0.15,
                lw=0,
            )

    bands(ax, agg["curves"], lo, hi, lambda a: f"{LABELS[a]} (n={len(agg['runs'][a])} seeds)")
    if task.success:
        ax3 = axes[2]
        bands(ax3, agg["success_curves"], 0.0, 1.0, lambda a: LABELS[a])
        ax3.set_xlim(0, args.steps)
        ax3.set_ylim(-0.02, 1.02)
        ax3.set_xlabel("environment steps")
        ax3.set_ylabel(f"greedy success rate ({task.eval_episodes} episodes)")
        ax3.set_title("success rate, mean ± std over seeds")
        ax3.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
        ax3.grid(alpha=0.3)
    ax.axhline(task.threshold, color="black", ls="--", lw=1, label=f"threshold {task.threshold:.0f}")
    ax.set_xlim(0, args.steps)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"greedy evaluation return (mean of {task.eval_episodes} episodes)")
    variant = f" ({task.variant})" if task.variant else ""
    ax.set_title(f"{task.env}{variant}: mean ± std over seeds {', '.join(map(str, args.seeds))}")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=4, frameon=False)

    # Right: each seed's first step at the threshold (a cross above the axis: not reached).
    for i, algo in enumerate(args.algos):
        reach = agg["reach"][algo]
        if not reach:
            continue
        got = sorted(v for v in reach.values() if v is not None)
        miss = len(reach) - len(got)
        gap = 0.6 / max(len(reach), 1)  # the seeds of one algorithm stay within +-0.3
        ax2.scatter(
            [i + gap * (k - (len(got) - 1) / 2) for k in range(len(got))], got, color=COLORS[algo], s=28, zorder=3
        )
        if miss:
            ax2.scatter([i] * miss, [args.steps * 1.05] * miss, marker="x", color=COLORS[algo], s=40, zorder=3)
        med = median_steps(reach)
        if med is not None:
            ax2.hlines(med, i - 0.3, i + 0.3, color=COLORS[algo], lw=2)
    ax2.set_xticks(range(len(args.algos)), [LABELS[a].replace(" (uniform)", "") for a in args.algos])
    ax2.set_xlim(-0.6, len(args.algos) - 0.4)
    # Above the budget's line, inside the axes: the crosses of seeds that never got there.
    ax2.axhline(args.steps, color="grey", ls=":", lw=1)
    ax2.set_ylim(0, args.steps * 1.1)
    ax2.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
    ax2.set_ylabel(f"first env step with eval return >= {task.threshold:.0f}")
    ax2.set_title("per seed (bar: median)\nx above the budget: never reached", fontsize=10)
    ax2.grid(alpha=0.3, axis="y")
    return sweep.save_figure(fig, name)


# --------------------------------------------------------------------------- report


def held_fraction(evals: dict[int, float], threshold: float) -> tuple[int, int]:
    """(evaluations >= threshold, evaluations) from the first one >= threshold on."""
    steps = sorted(evals)
    first = next((i for i, st in enumerate(steps) if evals[st] >= threshold), None)
    if first is None:
        return 0, 0
    tail = steps[first:]
    return sum(evals[st] >= threshold for st in tail), len(tail)


def faster_line(bt_algo: str, base: str, reach: dict, thr: float, task: Task) -> str:
    bt, dq = reach[bt_algo], reach[base]
    common = sorted(set(bt) & set(dq))
    faster = sum(1 for s in common if _inf(bt[s]) < _inf(dq[s]))
    slower = sum(1 for s in common if _inf(bt[s]) > _inf(dq[s]))
    mb, md = median_steps(bt), median_steps(dq)
    med_faster = _inf(mb) < _inf(md)
    if med_faster and faster > len(common) / 2:
        verdict = "yes"
    elif not med_faster and faster <= slower:
        verdict = "no"
    elif med_faster and faster > slower:
        verdict = "not shown (faster by the median, but tied in most seeds)"
    else:
        verdict = "not shown (the median and the seed-by-seed comparison disagree)"
    b, d = LABELS[bt_algo], LABELS[base]
    return (
        f"- {b} reaches {thr:.0f} in fewer steps than {d}: **{verdict}**. Median steps "
        f"{fmt_steps(mb)} ({b}) vs {fmt_steps(md)} ({d}); seed by seed (same seed; 'not reached' "
        f"counts as slower) {b} is faster in {faster}, slower in {slower} and tied in "
        f"{len(common) - faster - slower} of {len(common)}. Steps are resolved to the "
        f"{task.eval_interval:,}-step evaluation interval."
    )


def reading(task: Task, agg: dict, args) -> list[str]:
    reach, runs, thr = agg["reach"], agg["runs"], task.threshold
    algos = [a for a in args.algos if reach.get(a)]
    out = []
    for mark in task.marks:
        if all(any(mark in e for e in runs[a].values()) for a in algos):
            cells = "; ".join(f"{LABELS[a]} {ms([e[mark] for e in runs[a].values() if mark in e])}" for a in algos)
            out.append(f"- Return at {mark:,} steps (mean ± std over seeds): {cells}.")
    if task.success:
        for mark in task.marks:
            rates = {a: [e[mark] for e in agg["success"][a].values() if mark in e] for a in algos}
            if all(rates.values()):
                out.append(
                    f"- Success rate at {mark:,} steps (mean ± std over seeds): "
                    + "; ".join(f"{LABELS[a]} {rate_ms(rates[a])}" for a in algos)
                    + "."
                )
    out.append(
        f"- Seeds reaching {thr:.0f} within {args.steps:,} steps: "
        + "; ".join(
            f"{LABELS[a]} {sum(v is not None for v in reach[a].values())} of {len(reach[a])} "
            f"(median steps {fmt_steps(median_steps(reach[a]))})"
            for a in algos
        )
        + "."
    )
    for bt_algo, base in PAIRS:
        if reach.get(bt_algo) and reach.get(base):
            out.append(faster_line(bt_algo, base, reach, thr, task))
    ranked = sorted(algos, key=lambda a: _inf(median_steps(reach[a])))
    order = ""
    for i, a in enumerate(ranked):
        if i:
            tied = _inf(median_steps(reach[a])) == _inf(median_steps(reach[ranked[i - 1]]))
            order += " = " if tied else " < "
        order += f"{LABELS[a]} ({fmt_steps(median_steps(reach[a]))})"
    out.append(f"- By median steps to {thr:.0f} the order is {order}.")
    parts = []
    for a in algos:
        h, n = map(sum, zip(*(held_fraction(e, thr) for e in runs[a].values())))
        if n:
            parts.append(f"{LABELS[a]} {h} of {n}")
    if parts:
        out.append(
            f"- Evaluations >= {thr:.0f} from each seed's first one on (does it stay there?): " + "; ".join(parts) + "."
        )
    terminated, episodes = agg["ends"]
    out.append(
        f"- Training episodes that ended by termination (not the time limit), all runs together: "
        f"{terminated:,} of {episodes:,}."
        + (
            " With none, backtrack weights have no exact terminal value to start from: "
            "[notes/backtrack-truncation.md](notes/backtrack-truncation.md) measures what the "
            "sampler draws instead (the batches, BT's parameters, reacher's saturated actors)."
            if not terminated
            else ""
        )
    )
    if any(len(runs[a]) < len(args.seeds) for a in args.algos):
        counts = ", ".join(f"{a}: {len(runs[a])}" for a in args.algos)
        out.append(
            f"- **Incomplete sweep** ({counts} of {len(args.seeds)} seeds): the numbers above "
            "are over the completed runs only."
        )
    out.append(f"- {len(args.seeds)} seeds is a small sample: one seed more or less can flip a count above.")
    out += list(task.notes)
    return out


def ms(xs: list[float]) -> str:
    m, sd = mean_sd(xs)
    return f"{m:.1f} ± {sd:.1f}"


def rate_ms(xs: list[float]) -> str:
    m, sd = mean_sd(xs)
    return f"{m:.2f} ± {sd:.2f}"


def report(name: str, task: Task, agg: dict, args, sweep_res: dict | None) -> None:
    runs = agg["runs"]
    done = [a for a in args.algos if runs[a]]
    cmd = f".venv/bin/python {SCRIPT} {name}"
    if args.out != default_out(name):
        cmd += f" --out {args.out}"
    if args.seeds != list(range(5)):
        cmd += " --seeds " + " ".join(map(str, args.seeds))
    if args.steps != task.steps:
        cmd += f" --steps {args.steps}"
    if args.algos != list(task.algos):
        cmd += " --algos " + " ".join(args.algos)
    if args.jobs != 1:
        cmd += f" --jobs {args.jobs}"
    paths = []
    for a in done:
        src = Run(a, task.env, min(runs[a]), args.steps).path(args.out)
        shutil.copyfile(src / "config.toml", sweep.RESULTS_DIR / f"{name}-{a}.toml")
        paths.append(src)
    diff = sweep.config_diff(paths)
    walls = [m["wall_s"] for m in agg["markers"]]
    L = [
        f"## {task.env}: "
        + " vs ".join(LABELS[a] for a in args.algos)
        + (f" ({task.variant})" if task.variant else ""),
        "",
        f"Greedy evaluation return (mean over {task.eval_episodes} episodes, every {task.eval_interval:,} "
        f"env steps) against environment steps; {args.steps:,} steps per run, seeds "
        f"{' '.join(map(str, args.seeds))}, one actor, "
        + (
            f"the `{task.preset}` preset with the `--set`s below"
            if task.preset
            else f"the tuned `{task.env}` defaults of `agent presets` (no `--preset`)"
        )
        + f". The issue asks for: {task.target}",
        "",
        f"- Reproduce: `{cmd}` (from the repository root; build first with `cargo build --release -p agent`; "
        "complete runs are skipped, so the command resumes a cut-short sweep; `--no-run` only re-aggregates). "
        f"Each run is `agent train --algo <ALGO> --env {task.env} --steps {args.steps} --seed <S>"
        + (f" --preset {task.preset}" if task.preset else "")
        + "".join(f" --set {shlex.quote(s)}" for s in sets_for(task, args.steps))
        + "`.",
        f"- Machine: {sweep.machine_line()}.",
        f"- Date: {_dt.date.today().isoformat()}{sweep.run_dates(agg['markers'])}. "
        f"Commits: {sweep.commits(agg['markers'])}.",
        f"- Plot: [results/{name}.png](results/{name}.png). Resolved configs (lowest seed): "
        + ", ".join(f"[results/{name}-{a}.toml](results/{name}-{a}.toml)" for a in done)
        + ".",
    ]
    if diff:
        L.append(
            "- The configs differ only in "
            + ", ".join(f"`{k}`" for k in diff)
            + (
                " — **more than the algorithm: check**"
                if sweep.beyond_algo(diff)
                else " (the algorithm: learner and sampler); the `[per]` and `[backtrack]` tables are in all "
                "of them, "
                "used only by their own algorithm"
            )
            + "."
        )
    if walls:
        L.append(
            f"- Wall time per run: {min(walls):.0f}-{max(walls):.0f} s "
            f"(median {statistics.median(walls):.0f} s; {args.jobs} run(s) at a time)."
        )
    if sweep_res and sweep_res.get("not_run"):
        L.append(f"- **Not run** (time budget or failure): {', '.join(sweep_res['not_run'])}.")
    L += [
        "",
        f"![{task.env} evaluation return](results/{name}.png)",
        "",
        "Left: the mean over seeds of each evaluation's return, with a ± one std band. Middle: each "
        f"seed's first evaluation step with a return >= {task.threshold:.0f}."
        + (
            ' Right: the greedy success rate (info["is_success"] at each episode\'s last step), mean ± std.'
            if task.success
            else ""
        ),
        "",
        "### Evaluation return, mean ± std over seeds",
        "",
        "| env steps | " + " | ".join(f"{LABELS[a]} (n={len(runs[a])})" for a in args.algos) + " |",
        "|---:|" + "---:|" * len(args.algos),
    ]
    by_step = {a: {st: (m, s) for st, m, s in agg["curves"][a]} for a in args.algos}
    for st in sorted(set().union(*(set(d) for d in by_step.values()))):
        cells = [f"{by_step[a][st][0]:.1f} ± {by_step[a][st][1]:.1f}" if st in by_step[a] else "—" for a in args.algos]
        L.append(f"| {st:,} | " + " | ".join(cells) + " |")
    L += ["", "(std: sample standard deviation over seeds, ddof=1.)", ""]
    if task.success:
        L += [
            "### Evaluation success rate, mean ± std over seeds",
            "",
            "| env steps | " + " | ".join(LABELS[a] for a in args.algos) + " |",
            "|---:|" + "---:|" * len(args.algos),
        ]
        rates = {a: {st: (m, s) for st, m, s in agg["success_curves"][a]} for a in args.algos}
        for st in sorted(set().union(*(set(d) for d in rates.values()))):
            L.append(
                f"| {st:,} | "
                + " | ".join(
                    f"{rates[a][st][0]:.2f} ± {rates[a][st][1]:.2f}" if st in rates[a] else "—" for a in args.algos
                )
                + " |"
            )
        L.append("")
    L += [
        f"### Per seed: first evaluation step with return >= {task.threshold:.0f}, and final return",
        "",
        "| seed | "
        + " | ".join(f"{LABELS[a]}: steps" for a in args.algos)
        + " | "
        + " | ".join(f"{LABELS[a]}: final" for a in args.algos)
        + " |",
        "|---:|" + "---:|" * (2 * len(args.algos)),
    ]
    for s in args.seeds:
        c1 = [fmt_steps(agg["reach"][a][s]) if s in agg["reach"][a] else "(no run)" for a in args.algos]
        c2 = [f"{runs[a][s][args.steps]:.1f}" if s in runs[a] else "(no run)" for a in args.algos]
        L.append(f"| {s} | " + " | ".join(c1 + c2) + " |")
    L.append(
        "| **median** | "
        + " | ".join(fmt_steps(median_steps(agg["reach"][a])) for a in args.algos)
        + " | "
        + " | ".join(
            f"{statistics.median(e[args.steps] for e in runs[a].values()):.1f}" if runs[a] else "—" for a in args.algos
        )
        + " |"
    )
    L += [
        "",
        "(The median of steps counts a seed that never reached the threshold as slower than any that did.)",
        "",
        "### Reading",
        "",
    ] + reading(task, agg, args)
    sweep.write_section(name, SCRIPT, L)


def default_out(name: str) -> Path:
    return Path("/tmp/bt-experiments") / name


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("task", choices=list(TASKS))
    ap.add_argument("--out", type=Path, help="where the run dirs go (default /tmp/bt-experiments/<task>)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)), help="default: 0 1 2 3 4")
    ap.add_argument("--algos", nargs="+", choices=list(LABELS), help="default: the task's")
    ap.add_argument("--steps", type=int, help="default: the task's budget")
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1)")
    ap.add_argument(
        "--max-minutes",
        type=float,
        help="start no new run once the sweep has run this long (then aggregate what is there)",
    )
    ap.add_argument("--no-run", action="store_true", help="only aggregate the runs already in --out")
    args = ap.parse_args()
    task = TASKS[args.task]
    args.out = (args.out or default_out(args.task)).resolve()
    args.steps = args.steps or task.steps
    args.algos = args.algos or list(task.algos)

    res = None if args.no_run else sweep.run_all(runs_for(task, args), args.out, args.jobs, args.max_minutes)
    agg = aggregate(task, args)
    if not any(agg["runs"].values()):
        sweep.log(f"no complete run under {args.out}")
        return 1
    plot(args.task, task, agg, args)
    report(args.task, task, agg, args, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
