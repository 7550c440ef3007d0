"""CartPole-v1: greedy evaluation return against environment steps for DQN,
PER DQN and BT DQN, over several seeds.

Runs `agent train` for every algorithm x seed (one run at a time: the agent and
the env-server it starts use both cores of a small machine), skips runs that
are already complete (so an interrupted sweep resumes where it stopped), then
aggregates the eval curves and writes

    docs/RESULTS.md                    (the "CartPole-v1" section)
    docs/results/cartpole.png          (mean +- std over seeds per algorithm)
    docs/results/cartpole-<algo>.toml  (one resolved config per algorithm)

Usage (from the repository root):

    .venv/bin/python scripts/experiments/cartpole.py
    .venv/bin/python scripts/experiments/cartpole.py --out /tmp/bt-experiments/cartpole
    .venv/bin/python scripts/experiments/cartpole.py --no-run          # aggregate only
    .venv/bin/python scripts/experiments/cartpole.py --max-minutes 30  # start no run after 30 min

Target (the issue): BT DQN reaches a mean evaluation return of 475 within
50,000 environment steps in most seeds, and in fewer steps than DQN.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import shlex
import shutil
import statistics
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import machine  # noqa: E402  (scripts/machine.py)
AGENT = ROOT / "target" / "release" / "agent"
DOCS = ROOT / "docs"
RESULTS_MD = DOCS / "RESULTS.md"
RESULTS_DIR = DOCS / "results"
PLOT = RESULTS_DIR / "cartpole.png"

ENV = "CartPole-v1"
ALGOS = ["dqn", "per-dqn", "bt-dqn"]
LABELS = {"dqn": "DQN (uniform)", "per-dqn": "PER DQN", "bt-dqn": "BT DQN"}
COLORS = {"dqn": "tab:blue", "per-dqn": "tab:orange", "bt-dqn": "tab:green"}
THRESHOLD = 475.0
DONE_MARKER = "experiment-done.json"

BEGIN = "<!-- cartpole:begin (written by scripts/experiments/cartpole.py) -->"
END = "<!-- cartpole:end -->"


def log(msg: str) -> None:
    print(f"[cartpole] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- runs

def run_dir(out: Path, algo: str, seed: int) -> Path:
    return out / f"{algo}-seed{seed}"


def read_evals(path: Path) -> dict[int, dict]:
    """step -> eval record (the last one written for that step)."""
    evals: dict[int, dict] = {}
    f = path / "metrics.jsonl"
    if not f.exists():
        return evals
    for line in f.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # a torn last line of an interrupted run
            continue
        if rec.get("kind") == "eval":
            evals[int(rec["step"])] = rec
    return evals


def is_complete(path: Path, algo: str, seed: int, args) -> bool:
    """Finished, and with the settings this sweep asks for."""
    if not (path / DONE_MARKER).exists() or not (path / "config.toml").exists():
        return False
    cfg = tomllib.loads((path / "config.toml").read_text())
    want = {
        "algo": algo, "env_id": ENV, "seed": seed, "total_steps": args.steps,
        "eval_episodes": args.eval_episodes, "eval_interval": args.eval_interval,
    }
    if any(cfg.get(k) != v for k, v in want.items()):
        log(f"{path.name}: config differs from this sweep's ({want}); rerunning")
        return False
    evals = read_evals(path)
    return args.steps in evals and all(
        r.get("eval_episodes") == args.eval_episodes for r in evals.values())


def train_cmd(algo: str, seed: int, path: Path, args) -> list[str]:
    return [
        str(AGENT), "train", "--algo", algo, "--env", ENV,
        "--steps", str(args.steps), "--seed", str(seed), "--run-dir", str(path),
        "--set", f"eval_episodes={args.eval_episodes}",
        "--set", f"eval_interval={args.eval_interval}",
    ]


def do_runs(args) -> dict:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    if not AGENT.exists():
        log("target/release/agent missing: cargo build --release -p agent")
        subprocess.run(["cargo", "build", "--release", "-p", "agent"], cwd=ROOT, check=True)
    t_start = time.monotonic()
    # Seed-major order, so that a sweep cut short still has every algorithm
    # on the same seeds.
    todo = [(a, s) for s in args.seeds for a in args.algos]
    skipped = []
    for i, (algo, seed) in enumerate(todo, 1):
        path = run_dir(out, algo, seed)
        if is_complete(path, algo, seed, args):
            log(f"[{i}/{len(todo)}] {path.name}: complete, skipped")
            continue
        elapsed = (time.monotonic() - t_start) / 60
        if args.max_minutes is not None and elapsed >= args.max_minutes:
            log(f"[{i}/{len(todo)}] {path.name}: not started, {elapsed:.1f} min "
                f">= --max-minutes {args.max_minutes}")
            skipped.append(path.name)
            continue
        if path.exists():  # an interrupted or stale run: start it over
            shutil.rmtree(path)
        cmd = train_cmd(algo, seed, path, args)
        log(f"[{i}/{len(todo)}] {shlex.join(cmd)}")
        t0 = time.monotonic()
        with open(out / f"{path.name}.log", "w") as logf:
            rc = subprocess.run(cmd, cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT).returncode
        wall = time.monotonic() - t0
        if rc != 0:
            log(f"    failed (exit {rc}); see {out / (path.name + '.log')}")
            skipped.append(path.name)
            continue
        (path / DONE_MARKER).write_text(json.dumps(
            {"algo": algo, "seed": seed, "steps": args.steps, "wall_s": round(wall, 1),
             "finished": _dt.datetime.now().astimezone().isoformat(timespec="seconds")}) + "\n")
        final = read_evals(path).get(args.steps, {}).get("mean_return")
        log(f"    done in {wall:.0f} s; final eval {final}")
    return {"not_run": skipped, "sweep_minutes": (time.monotonic() - t_start) / 60}


# --------------------------------------------------------------------------- aggregation

def aggregate(args) -> dict:
    runs: dict[str, dict[int, dict[int, dict]]] = {}
    walls: dict[str, list[float]] = {}
    finished: list[str] = []
    for algo in args.algos:
        runs[algo] = {}
        walls[algo] = []
        for seed in args.seeds:
            path = run_dir(args.out, algo, seed)
            if is_complete(path, algo, seed, args):
                runs[algo][seed] = read_evals(path)
                marker = json.loads((path / DONE_MARKER).read_text())
                walls[algo].append(marker.get("wall_s", float("nan")))
                if marker.get("finished"):
                    finished.append(marker["finished"])
    curves = {}
    for algo, by_seed in runs.items():
        steps = sorted(set.intersection(*(set(e) for e in by_seed.values()))) if by_seed else []
        rows = []
        for st in steps:
            vals = [by_seed[s][st]["mean_return"] for s in sorted(by_seed)]
            rows.append((st, statistics.fmean(vals),
                         statistics.stdev(vals) if len(vals) > 1 else 0.0))
        curves[algo] = rows
    reach = {algo: {s: next((st for st in sorted(e) if e[st]["mean_return"] >= THRESHOLD), None)
                    for s, e in by_seed.items()} for algo, by_seed in runs.items()}
    final = {algo: {s: e[max(e)]["mean_return"] for s, e in by_seed.items()}
             for algo, by_seed in runs.items()}
    return {"runs": runs, "curves": curves, "reach": reach, "final": final, "walls": walls, "finished": finished}


def median_steps(reach: dict[int, int | None]) -> float | None:
    """Median steps-to-475 over seeds, a seed that never reached it counting as
    infinitely many (None if the median itself is "not reached")."""
    vals = sorted(math.inf if v is None else v for v in reach.values())
    if not vals:
        return None
    m = statistics.median(vals)
    return None if math.isinf(m) else m


def fmt_steps(v) -> str:
    return "not reached" if v is None else f"{int(v):,}"


# --------------------------------------------------------------------------- plot

def plot(agg: dict, args) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.8), dpi=130,
                                  gridspec_kw={"width_ratios": [3.2, 1]})
    for algo in args.algos:
        rows = agg["curves"][algo]
        if not rows:
            continue
        x = [r[0] for r in rows]
        m = [r[1] for r in rows]
        sd = [r[2] for r in rows]
        n = len(agg["runs"][algo])
        ax.plot(x, m, color=COLORS.get(algo), lw=2, marker="o", ms=3,
                label=f"{LABELS.get(algo, algo)} (n={n} seeds)")
        ax.fill_between(x, [max(0.0, a - b) for a, b in zip(m, sd)], [min(500.0, a + b) for a, b in zip(m, sd)],
                        color=COLORS.get(algo), alpha=0.15, lw=0)
    ax.axhline(THRESHOLD, color="black", ls="--", lw=1, label=f"target {THRESHOLD:.0f}")
    ax.set_xlim(0, args.steps)
    ax.set_ylim(0, 520)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"greedy evaluation return (mean of {args.eval_episodes} episodes)")
    ax.set_title(f"{ENV}: mean ± std over seeds {', '.join(map(str, args.seeds))}")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=4, frameon=False)

    # Right: each seed's first step at 475 (a cross above the axis: not reached).
    for i, algo in enumerate(args.algos):
        reach = agg["reach"][algo]
        if not reach:
            continue
        got = [v for v in reach.values() if v is not None]
        miss = len(reach) - len(got)
        jitter = [i + 0.12 * (k - (len(got) - 1) / 2) for k in range(len(got))]
        ax2.scatter(jitter, sorted(got), color=COLORS.get(algo), s=28, zorder=3)
        if miss:
            ax2.scatter([i] * miss, [args.steps * 1.04] * miss, marker="x", color=COLORS.get(algo),
                        s=40, zorder=3, clip_on=False)
        med = median_steps(reach)
        if med is not None:
            ax2.hlines(med, i - 0.3, i + 0.3, color=COLORS.get(algo), lw=2)
    ax2.set_xticks(range(len(args.algos)), [LABELS.get(a, a).replace(" (uniform)", "") for a in args.algos])
    ax2.set_xlim(-0.6, len(args.algos) - 0.4)
    ax2.set_ylim(0, args.steps)
    ax2.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{int(v):,}"))
    ax2.set_ylabel(f"first env step with eval return >= {THRESHOLD:.0f}")
    ax2.set_title("per seed (bar: median)")
    ax2.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    PLOT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PLOT)
    plt.close(fig)
    log(f"wrote {PLOT.relative_to(ROOT)}")


# --------------------------------------------------------------------------- configs

def copy_configs(agg: dict, args) -> list[str]:
    """Copy one resolved config per algorithm (the lowest seed's) and say how
    they differ from each other."""
    cfgs = {}
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    for algo in args.algos:
        if not agg["runs"][algo]:
            continue
        seed = min(agg["runs"][algo])
        src = run_dir(args.out, algo, seed) / "config.toml"
        shutil.copyfile(src, RESULTS_DIR / f"cartpole-{algo}.toml")
        cfgs[algo] = tomllib.loads(src.read_text())

    def flat(d, pre=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{pre}{k}.")
            else:
                yield f"{pre}{k}", v

    flats = {a: dict(flat(c)) for a, c in cfgs.items()}
    keys = sorted(set().union(*flats.values())) if flats else []
    return [k for k in keys if len({repr(f.get(k)) for f in flats.values()}) > 1]


# --------------------------------------------------------------------------- report

def machine_line() -> str:
    gib = machine.memory_gib()
    mem = "" if gib is None else f", {gib:.0f} GiB RAM"
    return f"{machine.cpu_model()}, {os.cpu_count()} logical CPUs{mem}; {platform.system()} {platform.release()}; CPU only"


def git_commit() -> str:
    try:
        c = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT,
                                capture_output=True, text=True).stdout.splitlines()
        # This script's own outputs do not count.
        dirty = [ln[3:] for ln in status
                 if not ln[3:].startswith(("docs/RESULTS.md", "docs/results"))]
        if not dirty:
            return f"`{c}`"
        more = f", and {len(dirty) - 6} more" if len(dirty) > 6 else ""
        return (f"`{c}`, plus uncommitted changes in the work tree: "
                + ", ".join(f"`{d}`" for d in dirty[:6]) + more)
    except (OSError, subprocess.CalledProcessError):
        return "`unknown`"


def run_dates(agg: dict) -> str:
    days = sorted(agg["finished"])
    if not days:
        return ""
    span = days[0][:10] if days[0][:10] == days[-1][:10] else f"{days[0][:10]} to {days[-1][:10]}"
    return f" (runs finished {span}, {days[0][11:16]}-{days[-1][11:16]} UTC{days[-1][19:]})"


def mean_crossing(rows) -> int | None:
    return next((st for st, m, _ in rows if m >= THRESHOLD), None)


def _inf(v):
    return math.inf if v is None else v


def held_fraction(evals: dict[int, dict]) -> tuple[int, int]:
    """(evaluations >= 475, evaluations) from the first one >= 475 on."""
    steps = sorted(evals)
    first = next((i for i, st in enumerate(steps) if evals[st]["mean_return"] >= THRESHOLD), None)
    if first is None:
        return 0, 0
    tail = steps[first:]
    return sum(evals[st]["mean_return"] >= THRESHOLD for st in tail), len(tail)


def reading(agg: dict, args) -> list[str]:
    reach, final, n_seeds = agg["reach"], agg["final"], len(args.seeds)
    lab = lambda a: LABELS.get(a, a)  # noqa: E731
    algos = [a for a in args.algos if reach.get(a)]
    out = []
    bt = reach.get("bt-dqn", {})
    if not bt:
        return ["No complete BT DQN run: nothing to conclude."]
    n_bt = sum(v is not None for v in bt.values())
    most = n_bt > len(bt) / 2
    others = "; ".join(f"{lab(a)} {sum(v is not None for v in reach[a].values())} of {len(reach[a])}"
                       for a in algos if a != "bt-dqn")
    out.append(
        f"- **Target 1, BT DQN reaches 475 within {args.steps:,} steps in most seeds: "
        f"{'met' if most else 'not met'}.** {n_bt} of {len(bt)} seeds reach a greedy "
        f"{args.eval_episodes}-episode mean return >= 475 at some evaluation (first at "
        f"{fmt_steps(min((v for v in bt.values() if v is not None), default=None))} to "
        f"{fmt_steps(max((v for v in bt.values() if v is not None), default=None))} steps, "
        f"median {fmt_steps(median_steps(bt))})."
        + (f" This does not set BT DQN apart: {others}." if others else ""))
    dq = reach.get("dqn", {})
    if dq:
        common = sorted(set(bt) & set(dq))
        faster = sum(1 for s in common if _inf(bt[s]) < _inf(dq[s]))
        slower = sum(1 for s in common if _inf(bt[s]) > _inf(dq[s]))
        ties = len(common) - faster - slower
        mb, md = median_steps(bt), median_steps(dq)
        med_faster = _inf(mb) < _inf(md)
        if med_faster and faster > len(common) / 2:
            verdict = "met"
        elif not med_faster and faster <= slower:
            verdict = "not met"
        else:
            verdict = "not shown (the median and the seed-by-seed comparison disagree)"
        means = ""
        if all(v is not None for v in bt.values()) and all(v is not None for v in dq.values()):
            means = (f"; mean {statistics.fmean(bt.values()):,.0f} vs "
                     f"{statistics.fmean(dq.values()):,.0f}")
        out.append(
            f"- **Target 2, BT DQN reaches 475 in fewer steps than DQN: {verdict}.** Median "
            f"steps-to-475 {fmt_steps(mb)} (BT DQN) vs {fmt_steps(md)} (DQN){means}; seed by seed "
            f"(same seed; 'not reached' counts as slower) BT DQN is faster in {faster}, slower in "
            f"{slower} and tied in {ties} of {len(common)}. Evaluations are "
            f"{args.eval_interval:,} steps apart, so steps-to-475 is resolved to {args.eval_interval:,} "
            f"steps; the per-seed spread is {fmt_steps(min((v for v in dq.values() if v is not None), default=None))}"
            f" to {fmt_steps(max((v for v in dq.values() if v is not None), default=None))} for DQN "
            f"against a difference of {fmt_steps(abs(_inf(md) - _inf(mb)) if mb is not None and md is not None else None)} "
            "between the medians.")
    ranked = sorted(algos, key=lambda a: _inf(median_steps(reach[a])))
    out.append("- By median steps-to-475 the order is "
               + " < ".join(f"{lab(a)} ({fmt_steps(median_steps(reach[a]))})" for a in ranked) + ".")
    parts, all_held = [], True
    for a in algos:
        h, n = map(sum, zip(*(held_fraction(e) for e in agg["runs"][a].values())))
        at_end = sum(v >= THRESHOLD for v in final[a].values())
        all_held = all_held and h == n
        parts.append(f"{lab(a)}: {at_end} of {len(final[a])} seeds >= 475 at step {args.steps:,}, "
                     f"{h} of {n} evaluations >= 475 from each seed's first 475 on")
    out.append(("- Once at 475, every seed stays there (" if all_held else
                "- Not every seed holds 475 once it gets there; returns collapse and recover "
                "between evaluations (") + "; ".join(parts) + ").")
    crossing = {a: mean_crossing(agg["curves"][a]) for a in algos}
    out.append("- The mean curve over seeds (which averages seeds that are up with seeds that are down) "
               "first reaches 475 at: " + "; ".join(f"{lab(a)} {fmt_steps(crossing[a])}" for a in algos)
               + "; its best value: " + "; ".join(
                   f"{lab(a)} {max(r[1] for r in agg['curves'][a]):.1f} at "
                   f"{max(agg['curves'][a], key=lambda r: r[1])[0]:,}" for a in algos) + ".")
    if any(len(agg["runs"][a]) < n_seeds for a in args.algos):
        counts = ", ".join(f"{a}: {len(agg['runs'][a])}" for a in args.algos)
        out.append("- **Incomplete sweep**: not every algorithm has all seeds "
                   f"({counts} of {n_seeds}); the numbers above are over the completed runs only.")
    out.append(f"- {n_seeds} seeds is a small sample: the std band is wide and one seed more or less "
               "in a count above can flip a verdict.")
    return out


def report(agg: dict, cfg_diff: list[str], args, sweep: dict | None) -> None:
    today = _dt.date.today().isoformat()
    seeds_txt = " ".join(str(s) for s in args.seeds)
    cmd = ".venv/bin/python scripts/experiments/cartpole.py"
    if args.out != DEFAULT_OUT:
        cmd += f" --out {args.out}"
    if args.seeds != list(range(5)):
        cmd += f" --seeds {seeds_txt}"
    for flag, val, default in (("--steps", args.steps, 50_000),
                               ("--eval-episodes", args.eval_episodes, 20),
                               ("--eval-interval", args.eval_interval, 2_500)):
        if val != default:
            cmd += f" {flag} {val}"
    if args.algos != ALGOS:
        cmd += " --algos " + " ".join(args.algos)
    L = [BEGIN, f"## {ENV}: DQN vs PER DQN vs BT DQN", ""]
    L += [
        f"Greedy evaluation return (mean over {args.eval_episodes} episodes, every "
        f"{args.eval_interval:,} env steps) against environment steps; {args.steps:,} steps per run, "
        f"seeds {seeds_txt}, one actor, the tuned `CartPole-v1` defaults of `agent presets` "
        "(no `--preset`). "
        f"Target: BT DQN reaches a mean evaluation return of {THRESHOLD:.0f} within "
        f"{args.steps:,} steps in most seeds, and in fewer steps than DQN.",
        "",
        f"- Reproduce: `{cmd}` (from the repository root; build first with "
        "`cargo build --release -p agent`; the runs go one at a time, about a minute each on "
        "the machine below, and complete runs are skipped, so the command resumes a cut-short sweep; "
        "`--no-run` only re-aggregates). Each run is "
        f"`agent train --algo <ALGO> --env {ENV} --steps {args.steps} --seed <S> --run-dir <OUT>/<ALGO>-seed<S> "
        f"--set eval_episodes={args.eval_episodes} --set eval_interval={args.eval_interval}`.",
        f"- Machine: {machine_line()}.",
        f"- Date: {today}{run_dates(agg)}. Commit: {git_commit()}.",
        f"- Plot: [results/cartpole.png](results/cartpole.png). Resolved configs (seed "
        f"{args.seeds[0]}): " + ", ".join(f"[results/cartpole-{a}.toml](results/cartpole-{a}.toml)"
                                            for a in args.algos) + ".",
    ]
    if cfg_diff:
        extra = [k for k in cfg_diff if k != "algo"]
        L.append("- The configs differ only in " + ", ".join(f"`{k}`" for k in cfg_diff)
                 + (" — **more than the sampler: check**" if extra else
                    " (the replay sampler); the `[per]` and `[backtrack]` tables are present, "
                    "with the same values, in all three, and are used only by their own algorithm") + ".")
    walls = [w for ws in agg["walls"].values() for w in ws if not math.isnan(w)]
    if walls:
        L.append(f"- Wall time per run: {min(walls):.0f}-{max(walls):.0f} s "
                 f"(median {statistics.median(walls):.0f} s).")
    if sweep and sweep.get("not_run"):
        L.append(f"- **Not run** (time budget or failure): {', '.join(sweep['not_run'])}.")
    L += ["", "![CartPole-v1 evaluation return](results/cartpole.png)", "",
          "Left: the mean over seeds of each evaluation's return, with a ± one std band (clipped "
          f"to [0, 500]). Right: each seed's first evaluation step with a return >= {THRESHOLD:.0f}.", ""]

    # Curve table.
    L += ["### Evaluation return, mean ± std over seeds", ""]
    hdr = "| env steps | " + " | ".join(
        f"{LABELS.get(a, a)} (n={len(agg['runs'][a])})" for a in args.algos) + " |"
    L += [hdr, "|---:|" + "---:|" * len(args.algos)]
    by_step = {a: {st: (m, s) for st, m, s in agg["curves"][a]} for a in args.algos}
    for st in sorted(set().union(*(set(d) for d in by_step.values()))):
        cells = [f"{by_step[a][st][0]:.1f} ± {by_step[a][st][1]:.1f}" if st in by_step[a] else "—"
                 for a in args.algos]
        L.append(f"| {st:,} | " + " | ".join(cells) + " |")
    L += ["", "(std: sample standard deviation over seeds, ddof=1.)", ""]

    # Per seed.
    L += [f"### Per seed: first evaluation step with mean return >= {THRESHOLD:.0f}, and final return", ""]
    L += ["| seed | " + " | ".join(f"{LABELS.get(a, a)}: steps to {THRESHOLD:.0f}" for a in args.algos)
          + " | " + " | ".join(f"{LABELS.get(a, a)}: final" for a in args.algos) + " |",
          "|---:|" + "---:|" * (2 * len(args.algos))]
    for s in args.seeds:
        c1 = [fmt_steps(agg["reach"][a][s]) if s in agg["reach"][a] else "(no run)" for a in args.algos]
        c2 = [f"{agg['final'][a][s]:.1f}" if s in agg["final"][a] else "(no run)" for a in args.algos]
        L.append(f"| {s} | " + " | ".join(c1 + c2) + " |")
    L.append("| **reached** | " + " | ".join(
        f"{sum(v is not None for v in agg['reach'][a].values())} of {len(agg['reach'][a])}"
        for a in args.algos) + " | " + " | ".join(
        f"mean {statistics.fmean(agg['final'][a].values()):.1f}" if agg["final"][a] else "—"
        for a in args.algos) + " |")
    L.append("| **median** | " + " | ".join(fmt_steps(median_steps(agg["reach"][a])) for a in args.algos)
             + " | " + " | ".join(
        f"{statistics.median(agg['final'][a].values()):.1f}" if agg["final"][a] else "—"
        for a in args.algos) + " |")
    L += ["", "(Median steps-to-475 counts a seed that never reached 475 as slower than any that did.)", ""]

    L += ["### Reading", ""] + reading(agg, args) + ["", END]
    section = "\n".join(L) + "\n"

    if RESULTS_MD.exists():
        text = RESULTS_MD.read_text()
        if BEGIN in text and END in text:
            pre, rest = text.split(BEGIN, 1)
            post = rest.split(END, 1)[1].lstrip("\n")
            text = pre + section + ("\n" + post if post else "")
        else:
            text = text.rstrip("\n") + "\n\n" + section
    else:
        text = ("# Results\n\nLearning-curve experiments with the `agent` binary. Each section is "
                "written by the script it names; rerun that script to refresh it.\n\n" + section)
    RESULTS_MD.write_text(text)
    log(f"wrote {RESULTS_MD.relative_to(ROOT)}")


# --------------------------------------------------------------------------- main

DEFAULT_OUT = Path("/tmp/bt-experiments/cartpole")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where the run dirs go (default %(default)s)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)), help="default: 0 1 2 3 4")
    ap.add_argument("--algos", nargs="+", default=ALGOS, choices=ALGOS)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-interval", type=int, default=2_500)
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="start no new run once the sweep has run this long (then aggregate what is there)")
    ap.add_argument("--no-run", action="store_true", help="only aggregate the runs already in --out")
    ap.add_argument("--no-report", action="store_true", help="only run; write no docs")
    args = ap.parse_args()
    args.out = args.out.resolve()

    sweep = None if args.no_run else do_runs(args)
    if args.no_report:
        return 0
    agg = aggregate(args)
    if not any(agg["runs"].values()):
        log(f"no complete run under {args.out}")
        return 1
    cfg_diff = copy_configs(agg, args)
    plot(agg, args)
    report(agg, cfg_diff, args, sweep)
    for a in args.algos:
        log(f"{a}: reached 475 in {sum(v is not None for v in agg['reach'][a].values())}/"
            f"{len(agg['reach'][a])} seeds; steps {agg['reach'][a]}; final {agg['final'][a]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
