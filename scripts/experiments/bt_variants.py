"""Backtrack sampling's own parameters, measured: variants (one parameter
changed at a time from the defaults) of BT DQN on CartPole-v1 (steps to a
greedy return of 475, return at 50,000 steps) and on RobotGridWorld-v0 (mean
|Q - Q*| over training), and of BT DDPG on the Robot 2D arm (success rate and
return at 50,000 steps), over the same seeds as the main experiments.

The default rows and the reference rows (DQN, DDPG) are the runs of
`returns.py cartpole`, `grid_world.py` (tuned config) and `returns.py
robot2d`; run those first. Writes the "bt-variants" section of docs/EARLIER_RESULTS.md.

    .venv/bin/python scripts/experiments/bt_variants.py [--tasks cartpole grid-world robot2d] [--jobs 2]
    .venv/bin/python scripts/experiments/bt_variants.py --no-run
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import grid_world
import returns
import sweep
from sweep import Run

#: name -> (`--set`s, what changes). The defaults: h0 2, kappa 0.5, rho 0.2,
#: lambda_trunc 0.5, beta0 0.4, h_max the longest episode seen.
VARIANTS = {
    "rho0.5": (("backtrack.rho=0.5",), "rho 0.2 -> 0.5 (more uniform mixing)"),
    "kappa0.25": (("backtrack.kappa=0.25",), "kappa 0.5 -> 0.25 (horizon widens twice as fast)"),
    "h0_16": (("backtrack.h0=16.0",), "h0 2 -> 16 (a wider start)"),
    "lt1": (("backtrack.lambda_trunc=1.0",), "lambda_trunc 0.5 -> 1 (truncated episodes weigh as terminated)"),
    "lt0": (("backtrack.lambda_trunc=0.0",), "lambda_trunc 0.5 -> 0 (only terminated episodes are backtracked)"),
}
TASKS = ("cartpole", "grid-world", "robot2d")
#: The BT algorithm each task varies, and its base algorithm.
ALGOS = {"cartpole": ("bt-dqn", "dqn"), "grid-world": ("bt-dqn", "dqn"), "robot2d": ("bt-ddpg", "ddpg")}
#: Robot 2D's episodes all end by the time limit, so lambda_trunc scales every
#: weight alike and cancels in P(i) (lt1 would repeat the defaults), and at 0
#: no weight is left: P(i) is uniform, the IS weights 1, and BT DDPG is DDPG.
SKIP = {"robot2d": ("lt1", "lt0")}
DEFAULT_OUT = Path("/tmp/bt-experiments")
SCRIPT = "scripts/experiments/bt_variants.py"


def base_sets(task: str) -> tuple[str, ...]:
    if task in ("cartpole", "robot2d"):
        t = returns.TASKS[task]
        return returns.sets_for(t, t.steps)
    _, config_sets, _ = grid_world.CONFIGS["tuned"]
    return (*config_sets, "log_interval=1000", "eval_interval=20000")


def env_steps(task: str) -> tuple[str, int]:
    if task in ("cartpole", "robot2d"):
        t = returns.TASKS[task]
        return t.env, t.steps
    return grid_world.ENV, 20_000


def variant_runs(task: str, args) -> list[Run]:
    env, steps = env_steps(task)
    out = []
    for name, (sets, _) in variants(task).items():
        out += [Run(ALGOS[task][0], env, s, steps, name, None, (*base_sets(task), *sets)) for s in args.seeds]
    return out


def seeds_run(task: str, args) -> list[int]:
    """The seeds (of 0-9) with a complete run of some variant of `task`."""
    tune = args.out / f"{task}-bt-variants"
    probe = argparse.Namespace(**{**vars(args), "seeds": list(range(10))})
    return sorted({r.seed for r in variant_runs(task, probe) if sweep.is_complete(r, tune)})


def variants(task: str) -> dict:
    return {k: v for k, v in VARIANTS.items() if k not in SKIP.get(task, ())}


def reference_runs(task: str, algo: str, args) -> tuple[list[Run], Path]:
    """The main experiment's runs of `algo`, and the folder they are under."""
    env, steps = env_steps(task)
    if task in ("cartpole", "robot2d"):
        return [Run(algo, env, s, steps, "", None, base_sets(task)) for s in args.seeds], args.out / task
    return ([Run(algo, env, s, steps, "tuned", None, base_sets(task)) for s in args.seeds], args.out / "grid-world")


# --------------------------------------------------------------------------- per-run scores


def cartpole_scores(path: Path) -> dict:
    evals = {st: r["mean_return"] for st, r in sweep.by_step(path, "eval").items()}
    steps = sorted(evals)
    return {
        "reach": next((st for st in steps if evals[st] >= 475.0), None),
        "final": evals[steps[-1]],
        "mean": statistics.fmean(evals.values()),
    }


def robot2d_scores(path: Path) -> dict:
    evals = sweep.by_step(path, "eval")
    last = evals[max(evals)]
    return {
        "success": last["success_rate"],
        "final": last["mean_return"],
        "mean_success": statistics.fmean(r["success_rate"] for r in evals.values()),
    }


def grid_scores(path: Path) -> dict:
    errs = [statistics.fmean(r["q_error"].values()) for r in sweep.records(path, "interval") if "q_error" in r]
    return {"mean": statistics.fmean(errs), "final": errs[-1]}


def scores(task: str, runs: list[Run], out: Path) -> list[dict]:
    score = {"cartpole": cartpole_scores, "grid-world": grid_scores, "robot2d": robot2d_scores}[task]
    return [score(r.path(out)) for r in runs if sweep.is_complete(r, out)]


# --------------------------------------------------------------------------- report


def rows(task: str, args) -> list[tuple[str, str, list[dict]]]:
    bt, base = ALGOS[task]
    out = []
    for algo, label in ((base, f"{returns.LABELS[base]}, reference"), (bt, f"{returns.LABELS[bt]}, defaults")):
        runs, folder = reference_runs(task, algo, args)
        out.append((label, "", scores(task, runs, folder)))
    tune = args.out / f"{task}-bt-variants"
    for name, (_, about) in variants(task).items():
        runs = [r for r in variant_runs(task, args) if r.variant == name]
        out.append((f"{returns.LABELS[bt]}, {name}", about, scores(task, runs, tune)))
    return out


def cartpole_cells(sc: list[dict]) -> list[str]:
    reach = {i: s["reach"] for i, s in enumerate(sc)}
    return [
        f"{sum(v is not None for v in reach.values())} of {len(sc)}",
        returns.fmt_steps(returns.median_steps(reach)),
        returns.ms([s["final"] for s in sc]),
        returns.ms([s["mean"] for s in sc]),
    ]


def grid_cells(sc: list[dict]) -> list[str]:
    return [str(len(sc)), grid_world.ms([s["mean"] for s in sc]), grid_world.ms([s["final"] for s in sc])]


def robot2d_cells(sc: list[dict]) -> list[str]:
    return [
        str(len(sc)),
        returns.rate_ms([s["success"] for s in sc]),
        returns.rate_ms([s["mean_success"] for s in sc]),
        returns.ms([s["final"] for s in sc]),
    ]


#: task -> (the table's score columns, the cells of one row's runs).
COLUMNS = {
    "cartpole": (
        ("seeds reaching 475", "median steps to 475", "return at 50,000", "mean eval return over the run"),
        cartpole_cells,
    ),
    "grid-world": (("n", "mean \\|Q - Q*\\| over training", "at 20,000 steps"), grid_cells),
    "robot2d": (("n", "success rate at 50,000", "mean success rate over the run", "return at 50,000"), robot2d_cells),
}


def table(task: str, args) -> list[str]:
    head, cells = COLUMNS[task]
    L = ["| run | change | " + " | ".join(head) + " |", "|---|---|" + "---:|" * len(head)]
    for label, about, sc in rows(task, args):
        row = cells(sc) if sc else ["(no runs)"] + [""] * (len(head) - 1)
        L.append(f"| {label} | {about} | " + " | ".join(row) + " |")
    return L


def best(task: str, args) -> str:
    """Which run is best by each of the task's measures."""
    scored = [(label, sc) for label, _, sc in rows(task, args) if sc]
    if task == "cartpole":
        steps = {lab: returns._inf(returns.median_steps(dict(enumerate(s["reach"] for s in sc)))) for lab, sc in scored}
        final = {lab: statistics.fmean(s["final"] for s in sc) for lab, sc in scored}
        return (
            f"Fewest median steps to 475: {min(steps, key=steps.get)}; highest mean return at "
            f"50,000: {max(final, key=final.get)}."
        )
    if task == "robot2d":
        rate = {lab: statistics.fmean(s["success"] for s in sc) for lab, sc in scored}
        over = {lab: statistics.fmean(s["mean_success"] for s in sc) for lab, sc in scored}
        return (
            f"Highest success rate at 50,000: {max(rate, key=rate.get)}; highest over the run: "
            f"{max(over, key=over.get)}."
        )
    mean = {lab: statistics.fmean(s["mean"] for s in sc) for lab, sc in scored}
    final = {lab: statistics.fmean(s["final"] for s in sc) for lab, sc in scored}
    return (
        f"Lowest mean error over training: {min(mean, key=mean.get)}; lowest at the end: {min(final, key=final.get)}."
    )


def report(args) -> None:
    L = [
        "## Backtrack sampling's parameters, one at a time",
        "",
        "Backtrack-sampling variants against the defaults (h0 2, kappa 0.5, rho 0.2, lambda_trunc 0.5, "
        f"beta0 0.4, h_max the longest episode seen), seeds {' '.join(map(str, args.seeds))}, every other "
        "setting as in the main experiment of the task (same seeds, same budget); the reference rows are "
        "that experiment's runs.",
        "",
        f"- Reproduce: `.venv/bin/python {SCRIPT}` after `returns.py cartpole`, `grid_world.py` and "
        "`returns.py robot2d` (Robot 2D's rows: `--tasks robot2d --seeds 0 1 2 --jobs 2`).",
        f"- Machine: {sweep.machine_line()}. Commit: {sweep.git_commit()}.",
        "",
    ]
    titles = {
        "cartpole": "CartPole-v1, BT DQN (greedy return, 20 episodes every 2,500 steps)",
        "grid-world": "RobotGridWorld-v0, BT DQN, tuned config (mean over the four action classes)",
        "robot2d": "Robot2DReach-v0, BT DDPG (greedy success rate and return, 10 episodes every 2,500 steps)",
    }
    for task in TASKS:
        # Every task with runs is reported, over the seeds its variants ran with.
        done = seeds_run(task, args)
        if not done:
            continue
        targs = argparse.Namespace(**{**vars(args), "seeds": done})
        L += [
            f"### {titles[task]}",
            "",
            f"Seeds {' '.join(map(str, done))}.",
            "",
            *table(task, targs),
            "",
            best(task, targs),
            "",
        ]
    L.append("(mean ± std over seeds.)")
    sweep.write_section("bt-variants", SCRIPT, L)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the experiments' root (default %(default)s)")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-run", action="store_true")
    args = ap.parse_args()
    args.out = args.out.resolve()
    if not args.no_run:
        for task in args.tasks:
            sweep.run_all(variant_runs(task, args), args.out / f"{task}-bt-variants", args.jobs)
    report(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
