"""RobotGridWorld-v0, the paper's Fig. 1: mean |Q(s, a) - Q*(s, a)| per action
class (Up, Down, Left, Right) over training for DQN, PER DQN and BT DQN, with
Q* from the server's value iteration, over several seeds and the same step
budget, for two configs: the paper's preset (Table III) and the tuned defaults.

Writes

    docs/EARLIER_RESULTS.md                               (the "RobotGridWorld-v0" section)
    docs/results/grid-world-<config>.png          (four panels, mean +- std over seeds)
    docs/results/grid-world-<config>-<algo>.toml  (one resolved config per run kind)

Usage (from the repository root):

    .venv/bin/python scripts/experiments/grid_world.py             # runs, then the report
    .venv/bin/python scripts/experiments/grid_world.py --jobs 2    # two runs at a time
    .venv/bin/python scripts/experiments/grid_world.py --no-run    # aggregate only
"""

from __future__ import annotations

import argparse
import datetime as _dt
import shutil
import statistics
import sys
from pathlib import Path

import sweep
from sweep import Run

ENV = "RobotGridWorld-v0"
ALGOS = ["dqn", "per-dqn", "bt-dqn"]
LABELS = {"dqn": "DQN (uniform)", "per-dqn": "PER DQN", "bt-dqn": "BT DQN"}
COLORS = {"dqn": "tab:blue", "per-dqn": "tab:orange", "bt-dqn": "tab:green"}
CLASSES = ["up", "down", "left", "right"]
#: config name -> (preset, `--set`s, what it is). The sets repeat what the
#: preset and the tuned defaults already hold, so that a run made by an older
#: binary counts only if it had these values.
CONFIGS = {
    "paper": (
        "grid-world",
        ("env_kwargs.start=[]", "lr=1e-4"),
        "`--preset grid-world`: Table III (gamma 0.9, lr 1e-4, buffer 1e4, batch 64, epsilon 1 - step/total)",
    ),
    "tuned": (
        None,
        ("env_kwargs.start=[]", "lr=1e-3"),
        "no preset: the tuned `RobotGridWorld-v0` defaults of `agent presets` (Table III's values but lr 1e-3)",
    ),
}
DEFAULT_OUT = Path("/tmp/bt-experiments/grid-world")
SCRIPT = "scripts/experiments/grid_world.py"


def runs_for(config: str, args) -> list[Run]:
    preset, config_sets, _ = CONFIGS[config]
    sets = (*config_sets, f"log_interval={args.log_interval}", f"eval_interval={args.steps}")
    return [Run(a, ENV, s, args.steps, config, preset, sets) for s in args.seeds for a in args.algos]


# --------------------------------------------------------------------------- aggregation


def curves(config: str, args) -> dict:
    """algo -> {"seeds": [...], "steps": [...], class -> [[per-seed values] per step]}."""
    out = {}
    for algo in args.algos:
        per_seed = {}
        for run in (r for r in runs_for(config, args) if r.algo == algo):
            if sweep.is_complete(run, args.out):
                recs = {
                    st: r["q_error"]
                    for st, r in sweep.by_step(run.path(args.out), "interval").items()
                    if "q_error" in r
                }
                per_seed[run.seed] = recs
        if not per_seed:
            continue
        steps = sorted(set.intersection(*(set(v) for v in per_seed.values())))
        seeds = sorted(per_seed)
        out[algo] = {
            "seeds": seeds,
            "steps": steps,
            **{c: [[per_seed[s][st][c] for s in seeds] for st in steps] for c in CLASSES},
        }
    return out


def mean_over_training(c: dict, cls: str) -> list[float]:
    """Per seed: the error averaged over every logged step (the area under the
    curve divided by the budget)."""
    return [statistics.fmean(col) for col in zip(*c[cls])]


def ms(xs: list[float]) -> str:
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.fmean(xs):.4f} ± {sd:.4f}"


# --------------------------------------------------------------------------- plot


def plot(config: str, cur: dict, args) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8), dpi=120, sharex=True, sharey=True)
    for ax, cls in zip(axes.flat, CLASSES):
        for algo, c in cur.items():
            m = [statistics.fmean(v) for v in c[cls]]
            sd = [statistics.stdev(v) if len(v) > 1 else 0.0 for v in c[cls]]
            ax.plot(c["steps"], m, color=COLORS[algo], lw=1.8, label=f"{LABELS[algo]} (n={len(c['seeds'])})")
            # A band below a tenth of the mean would only stretch the log axis.
            ax.fill_between(
                c["steps"],
                [max(a - b, a / 10) for a, b in zip(m, sd)],
                [a + b for a, b in zip(m, sd)],
                color=COLORS[algo],
                alpha=0.15,
                lw=0,
            )
        ax.set_yscale("log")
        ax.set_title(f"{cls.capitalize()}_Errors: mean |Q - Q*| over cells")
        ax.grid(alpha=0.3, which="both")
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
    for ax in axes[1]:
        ax.set_xlabel("environment steps")
    axes[0][0].legend(loc="upper right")
    fig.suptitle(f"{ENV}, {config} config: mean ± std over seeds {', '.join(map(str, args.seeds))}")
    return sweep.save_figure(fig, f"grid-world-{config}")


# --------------------------------------------------------------------------- report


def section(config: str, cur: dict, args) -> list[str]:
    preset, _, about = CONFIGS[config]
    L = [f"### {config.capitalize()} config: {about}", ""]
    if not cur:
        return L + ["No complete run.", ""]
    paths = []
    for algo, c in cur.items():
        src = Run(algo, ENV, c["seeds"][0], args.steps, config, preset).path(args.out)
        shutil.copyfile(src / "config.toml", sweep.RESULTS_DIR / f"grid-world-{config}-{algo}.toml")
        paths.append(src)
    diff = sweep.config_diff(paths)
    L.append(
        f"- Resolved configs (seed {min(cur[a]['seeds'][0] for a in cur)}): "
        + ", ".join(f"[results/grid-world-{config}-{a}.toml](results/grid-world-{config}-{a}.toml)" for a in cur)
        + "; they differ only in "
        + ", ".join(f"`{k}`" for k in diff)
        + (" — **more than the algorithm: check**" if sweep.beyond_algo(diff) else "")
        + "."
    )
    L += ["", f"![grid world {config}](results/grid-world-{config}.png)", ""]

    L += ["Mean |Q - Q*| averaged over training (every logged step), mean ± std over seeds; lower is better:", ""]
    L += [
        "| class | " + " | ".join(f"{LABELS[a]} (n={len(cur[a]['seeds'])})" for a in cur) + " |",
        "|---|" + "---:|" * len(cur),
    ]
    auc = {a: {c: mean_over_training(cur[a], c) for c in CLASSES} for a in cur}
    for cls in CLASSES:
        L.append(f"| {cls.capitalize()}_Errors | " + " | ".join(ms(auc[a][cls]) for a in cur) + " |")
    logged = next(iter(cur.values()))["steps"]
    checkpoints = sorted({min(logged, key=lambda st: abs(st - f * args.steps)) for f in (0.1, 0.25, 0.5, 1.0)})
    L += [
        "",
        "Mean |Q - Q*| over the four classes at fixed steps, mean ± std over seeds:",
        "",
        "| env steps | " + " | ".join(LABELS[a] for a in cur) + " |",
        "|---:|" + "---:|" * len(cur),
    ]
    for st in checkpoints:
        cells = []
        for a in cur:
            i = cur[a]["steps"].index(st)
            per_seed = [statistics.fmean(vals) for vals in zip(*(cur[a][c][i] for c in CLASSES))]
            cells.append(ms(per_seed))
        L.append(f"| {st:,} | " + " | ".join(cells) + " |")
    L += ["", "Reading:", ""] + reading(auc, cur) + [""]
    return L


def reading(auc: dict, cur: dict) -> list[str]:
    out = []
    mean_all = {a: statistics.fmean(statistics.fmean(v) for v in auc[a].values()) for a in auc}
    ranked = sorted(auc, key=mean_all.get)
    out.append(
        "- Averaged over the four classes and over training, the order is "
        + " < ".join(f"{LABELS[a]} ({mean_all[a]:.4f})" for a in ranked)
        + "."
    )
    lowest = {cls: min(auc, key=lambda a: statistics.fmean(auc[a][cls])) for cls in CLASSES}
    out.append("- Lowest per class: " + ", ".join(f"{c.capitalize()} {LABELS[lowest[c]]}" for c in CLASSES) + ".")
    last = {a: statistics.fmean(statistics.fmean(cur[a][c][-1]) for c in CLASSES) for a in cur}
    out.append(
        f"- At the end of the budget ({cur[ranked[0]]['steps'][-1]:,} steps) the order is "
        + " < ".join(f"{LABELS[a]} ({last[a]:.4f})" for a in sorted(last, key=last.get))
        + ": once the errors are small, the last logged values are noise of the order of the "
        "differences between them (see the std column above)."
    )
    if "bt-dqn" in auc:
        for other in (a for a in auc if a != "bt-dqn"):
            common = sorted(set(cur["bt-dqn"]["seeds"]) & set(cur[other]["seeds"]))
            ib = {s: i for i, s in enumerate(cur["bt-dqn"]["seeds"])}
            io = {s: i for i, s in enumerate(cur[other]["seeds"])}
            seed_mean = lambda a, idx, s: statistics.fmean(auc[a][c][idx[s]] for c in CLASSES)  # noqa: E731
            wins = sum(seed_mean("bt-dqn", ib, s) < seed_mean(other, io, s) for s in common)
            out.append(
                f"- Seed by seed (same seed, four-class mean over training), BT DQN is lower than "
                f"{LABELS[other]} in {wins} of {len(common)} seeds."
            )
    return out


def report(all_cur: dict, args, sweeps: list[dict]) -> None:
    cmd = f".venv/bin/python {SCRIPT}"
    if args.out != DEFAULT_OUT:
        cmd += f" --out {args.out}"
    if args.seeds != list(range(5)):
        cmd += " --seeds " + " ".join(map(str, args.seeds))
    if args.steps != 20_000:
        cmd += f" --steps {args.steps}"
    markers = [
        sweep.marker(r, args.out) for cfg in args.configs for r in runs_for(cfg, args) if sweep.is_complete(r, args.out)
    ]
    walls = [m["wall_s"] for m in markers]
    L = [
        f"## {ENV}: Q-approximation error (the paper's Fig. 1)",
        "",
        f"Mean |Q(s, a) - Q*(s, a)| over the grid's non-terminal cells, one curve per action class, "
        f"logged every {args.log_interval:,} env steps; {args.steps:,} steps per run, seeds "
        f"{' '.join(map(str, args.seeds))}, one actor. The layout is the env's default 10 x 10 S-shaped "
        "maze; the agent's grid-world config starts each episode in a random free cell "
        "(`env_kwargs.start = []`), so every cell whose Q* is scored is visited. "
        "Q* comes from the server's value iteration (`GET /v1/instances/{id}/q_star`).",
        "",
        f"- Reproduce: `{cmd}` (build first with `cargo build --release -p agent`; complete runs are "
        "skipped; `--no-run` only re-aggregates). Each run is `agent train --algo <ALGO> --env "
        f"{ENV} [--preset grid-world] --steps {args.steps} --seed <S> --set log_interval={args.log_interval} "
        f"--set eval_interval={args.steps}`.",
        f"- The paper's 7,000 training epochs (episodes) are cut to the same {args.steps:,}-step budget "
        "for every config (`--steps` ends the run first; epsilon = 1 - step/total runs over the budget): "
        "at one update per step the full 7,000 episodes would take several times longer, for 15 runs.",
        f"- Machine: {sweep.machine_line()}.",
        f"- Date: {_dt.date.today().isoformat()}{sweep.run_dates(markers)}. Commits: {sweep.commits(markers)}.",
    ]
    if walls:
        L.append(
            f"- Wall time per run: {min(walls):.0f}-{max(walls):.0f} s "
            f"(median {statistics.median(walls):.0f} s; runs went {args.jobs} at a time)."
        )
    missing = [n for s in sweeps for n in s.get("not_run", [])]
    if missing:
        L.append(f"- **Not run** (time budget or failure): {', '.join(missing)}.")
    L.append("")
    for cfg in args.configs:
        L += section(cfg, all_cur[cfg], args)
    sweep.write_section("grid-world", SCRIPT, L)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where the run dirs go (default %(default)s)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    ap.add_argument("--algos", nargs="+", default=ALGOS, choices=ALGOS)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--log-interval", type=int, default=1_000)
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1)")
    ap.add_argument("--max-minutes", type=float)
    ap.add_argument("--no-run", action="store_true", help="only aggregate the runs already in --out")
    args = ap.parse_args()
    args.out = args.out.resolve()

    sweeps = (
        []
        if args.no_run
        else [
            sweep.run_all(
                [r for cfg in args.configs for r in runs_for(cfg, args)], args.out, args.jobs, args.max_minutes
            )
        ]
    )
    all_cur = {cfg: curves(cfg, args) for cfg in args.configs}
    if not any(all_cur.values()):
        sweep.log(f"no complete run under {args.out}")
        return 1
    for cfg in args.configs:
        if all_cur[cfg]:
            plot(cfg, all_cur[cfg], args)
    report(all_cur, args, sweeps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
