#!/usr/bin/env python3
"""Wall clock of Stable-Baselines3's DQN against `agent train` on CartPole-v1,
side by side: the same rl-baselines3-zoo hyperparameters (the agent's tuned
CartPole-v1 defaults, `agent presets`) and the same evaluation protocol (every
2500 env steps and at the end, 20 greedy episodes on an env of its own).

For each seed, in turn (the order alternating from seed to seed, so drift in the
machine's load falls on both sides): SB3's DQN (`scripts/sb3/run.py --algo dqn`, in the
optional environment of scripts/sb3/requirements.txt) and `agent train --algo
dqn` (and any further --algos), each in a subprocess of its own. Per run: the
wall time around the subprocess, the run's own time (the agent's `timing`
record; SB3's from its first import), the final greedy return and the
evaluation curve, env steps per second of wall time, peak RSS (the child's,
from wait4: the largest process of its tree; and the sum over its tree, sampled
every half second: the agent's env-server is a process of its own), the load
average before and after. The raw records go to --out as JSON (rewritten after
each run), the summary table to stdout.

    .venv/bin/python scripts/bench_sb3.py [--seeds 0 1 2] [--steps 50000] \\
        [--algos dqn bt-dqn] [--agent-args='--overlap on'] [--out PATH]
    .venv/bin/python scripts/bench_sb3.py --summary docs/results/sb3-vs-agent-cartpole.json
                          # print the table of saved results, measuring nothing

The SB3 environment (not part of `make run` or `make test`):

    python3 -m venv .venv-sb3
    .venv-sb3/bin/python -m pip install -r scripts/sb3/requirements.txt

Pass --agent-args with `=` (its value starts with a dash). SB3 stops at exactly
--steps (scripts/sb3/run.py), as the agent does; each record has the steps and
updates it ran, and steps_per_s counts its own steps.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import os
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import machine  # scripts/machine.py
import procs  # scripts/procs.py
import tomllib

ROOT = Path(__file__).resolve().parent.parent
#: $AGENT_BIN picks another agent binary.
AGENT = Path(os.environ.get("AGENT_BIN", ROOT / "target" / "release" / "agent"))
SB3_PYTHON = Path(os.environ.get("SB3_PYTHON", ROOT / ".venv-sb3" / "bin" / "python"))
SB3_RUNNER = ROOT / "scripts" / "sb3" / "run.py"
OUT_JSON = ROOT / "docs" / "results" / "sb3-vs-agent-cartpole.json"
ENV = "CartPole-v1"
SB3 = "sb3-dqn"
#: Seconds between samples of a run's process-tree RSS.
RSS_EVERY = 0.5
#: The agent's config fields that the comparison fixes (recorded per algorithm).
AGENT_KEYS = (
    "learner",
    "sampler",
    "total_steps",
    "actors",
    "overlap",
    "buffer_size",
    "batch_size",
    "learning_starts",
    "train_freq",
    "gradient_steps",
    "gamma",
    "loss",
    "target_update",
    "target_every",
    "max_grad_norm",
    "lr",
    "hidden",
    "double_dqn",
    "eps_start",
    "eps_end",
    "eps_fraction",
    "eval_interval",
    "eval_episodes",
    "checkpoint_interval",
)


def log(msg: str) -> None:
    print(f"[bench_sb3] {msg}", file=sys.stderr, flush=True)


def mib(kib: float) -> float:
    return round(kib / 1024, 1)


# --------------------------------------------------------------------------- one run


def measure(cmd: list[str], stdout: Path, stderr: Path) -> dict:
    """Run cmd to its end: wall time around it, its rusage (wait4) and its tree's peak RSS."""
    load_before = machine.loadavg()
    peak_tree = [0]
    done = threading.Event()
    with stdout.open("w") as out, stderr.open("w") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=err)

        def sample() -> None:  # never waits on p: wait4 below reaps it
            while not done.wait(RSS_EVERY):
                peak_tree[0] = max(peak_tree[0], procs.rss_kib(p.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            _, status, usage = os.wait4(p.pid, 0)
        except BaseException:
            p.kill()
            p.wait()
            raise
        wall = time.perf_counter() - t0
        done.set()
        sampler.join()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        tail = "\n".join(stderr.read_text(errors="replace").splitlines()[-20:])
        raise SystemExit(f"{shlex.join(cmd)} exited {p.returncode}:\n{tail}")
    return {
        "wall_s": wall,
        "peak_rss_mib": mib(usage.ru_maxrss),
        "peak_tree_rss_mib": mib(peak_tree[0]),
        "user_s": usage.ru_utime,
        "sys_s": usage.ru_stime,
        "loadavg_before": load_before,
        "loadavg_after": machine.loadavg(),
    }


def run_sb3(args, seed: int, tmp: Path) -> dict:
    cmd = [
        str(args.sb3_python),
        str(SB3_RUNNER),
        "--algo",
        "dqn",
        "--env",
        ENV,
        "--seed",
        str(seed),
        "--steps",
        str(args.steps),
        "--eval-interval",
        str(args.eval_interval),
        "--eval-episodes",
        str(args.eval_episodes),
        "--threads",
        str(args.sb3_threads),
    ]
    out, err = tmp / f"sb3-seed{seed}.out", tmp / f"sb3-seed{seed}.err"
    m = measure(cmd, out, err)
    res = json.loads(out.read_text().strip().splitlines()[-1])
    return {
        "system": SB3,
        "seed": seed,
        **m,
        "inner_wall_s": res["inner_wall_s"],
        "eval_s": res["eval_s"],
        "steps": res["steps"],
        "updates": res["updates"],
        "episodes": res["episodes"],
        "final_return": res["final_return"],
        "eval_curve": [[e["step"], e["mean"]] for e in res["evals"]],
        "steps_per_s": res["steps"] / m["wall_s"],
        "torch_num_threads": res["torch_num_threads"],
        "device": res["device"],
        "import_s": res["import_s"],
        "setup_s": res["setup_s"],
        "learn_s": res["learn_s"],
        "_versions": res["versions"],
        "_hyperparameters": res["hyperparameters"],
    }


def run_agent(args, algo: str, seed: int, runs: Path) -> dict:
    run_dir = runs / f"{ENV}-{algo}-seed{seed}"
    cmd = [
        str(args.agent),
        "train",
        "--algo",
        algo,
        "--env",
        ENV,
        "--seed",
        str(seed),
        "--steps",
        str(args.steps),
        "--run-dir",
        str(run_dir),
        "--set",
        f"eval_interval={args.eval_interval}",
        "--set",
        f"eval_episodes={args.eval_episodes}",
        *shlex.split(args.agent_args),
    ]
    out = runs / f"{algo}-seed{seed}.out"
    m = measure(cmd, out, runs / f"{algo}-seed{seed}.err")
    # "done: 3000 steps, 179 episodes, 1024 updates, ...": the interval records lag the end.
    done = re.search(r"^done: (\d+) steps, (\d+) episodes, (\d+) updates", out.read_text(), re.M)
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    evals = [r for r in records if r.get("kind") == "eval"]
    intervals = [r for r in records if r.get("kind") == "interval"]
    # A binary from before the timing record has none: then no inner time, and eval
    # time from the eval records.
    timing = next((r for r in records if r.get("kind") == "timing"), None)
    config = tomllib.loads((run_dir / "config.toml").read_text())
    steps = timing["step"] if timing else int(done.group(1)) if done else max(r["step"] for r in intervals + evals)
    return {
        "system": f"agent-{algo}",
        "seed": seed,
        **m,
        "inner_wall_s": timing["wall_s"] if timing else None,
        "eval_s": timing["parts"].get("eval") if timing else sum(e.get("seconds", 0.0) for e in evals),
        "steps": steps,
        "updates": int(done.group(3)) if done else None,
        "episodes": sum(r.get("kind") == "episode" for r in records),
        "final_return": evals[-1]["mean_return"],
        "eval_curve": [[e["step"], e["mean_return"]] for e in evals],
        "steps_per_s": steps / m["wall_s"],
        "timing": timing,
        "_config": {k: config.get(k) for k in AGENT_KEYS},
    }


# --------------------------------------------------------------------------- report


def med(xs) -> float:
    return statistics.median(xs)


def med0(xs) -> float | None:
    """The median of the values that are there (None where none is)."""
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def num(x, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if x is None else f"{x:>{width}.{digits}f}"


def summarize(results: dict) -> dict:
    """Per system medians, and SB3's wall time over each agent system's (per seed and of medians)."""
    by: dict[str, list[dict]] = {}
    for r in results["runs"]:
        by.setdefault(r["system"], []).append(r)
    systems = {
        s: {
            "runs": len(rs),
            **{
                f"median_{k}": med0([r[k] for r in rs])
                for k in ("wall_s", "inner_wall_s", "final_return", "steps_per_s", "peak_rss_mib", "peak_tree_rss_mib")
            },
        }
        for s, rs in by.items()
    }
    ratios = {}
    sb3 = {r["seed"]: r for r in by.get(SB3, [])}
    for s, rs in by.items():
        if s == SB3 or not sb3:
            continue
        per_seed = {str(r["seed"]): sb3[r["seed"]]["wall_s"] / r["wall_s"] for r in rs if r["seed"] in sb3}
        if per_seed:
            ratios[f"{SB3}/{s}"] = {
                "of_medians": systems[SB3]["median_wall_s"] / systems[s]["median_wall_s"],
                "median_per_seed": med(per_seed.values()),
                "per_seed": per_seed,
            }
    return {"systems": systems, "wall_ratios": ratios}


def table(summary: dict) -> str:
    head = (
        f"{'system':<16}{'runs':>5}{'wall s':>9}{'inner s':>9}{'return':>8}{'steps/s':>9}{'RSS MiB':>9}{'tree MiB':>9}"
    )
    lines = ["medians over seeds (wall: around the subprocess; inner: the run's own clock)", head]
    for s, m in summary["systems"].items():
        lines.append(
            f"{s:<16}{m['runs']:>5}{num(m['median_wall_s'], 9, 1)}{num(m['median_inner_wall_s'], 9, 1)}"
            f"{num(m['median_final_return'], 8, 1)}{num(m['median_steps_per_s'], 9, 0)}"
            f"{num(m['median_peak_rss_mib'], 9, 0)}{num(m['median_peak_tree_rss_mib'], 9, 0)}"
        )
    for name, r in summary["wall_ratios"].items():
        seeds = ", ".join(f"seed {k}: {v:.2f}" for k, v in r["per_seed"].items())
        lines.append(
            f"wall {name}: {r['of_medians']:.2f} (of medians), {r['median_per_seed']:.2f} (median per seed; {seeds})"
        )
    return "\n".join(lines)


def sha256(path: Path) -> str:
    """The binary's digest: builds from one commit with other changes in the tree say the same --version."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def agent_version(agent: Path) -> tuple[str, str | None]:
    out = subprocess.run([str(agent), "--version"], capture_output=True, text=True, check=True).stdout.strip()
    m = re.search(r"commit (\w+)", out)
    return out, m.group(1) if m else None


def repo_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def write_results(results: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(path)


# --------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=50_000, help="env steps per run (default: the zoo's 50000)")
    ap.add_argument("--algos", nargs="+", default=["dqn"], help="the agent's algorithms (default: dqn)")
    ap.add_argument("--agent", type=Path, default=AGENT, help=f"agent binary (default: $AGENT_BIN or {AGENT})")
    ap.add_argument(
        "--agent-args", default="", help="more `agent train` flags, one string (--agent-args='--overlap on')"
    )
    ap.add_argument(
        "--sb3-python",
        type=Path,
        default=SB3_PYTHON,
        help=f"interpreter of the SB3 environment (default: $SB3_PYTHON or {SB3_PYTHON})",
    )
    ap.add_argument("--sb3-threads", type=int, default=0, help="torch threads of SB3; 0 (default): torch's default")
    ap.add_argument("--eval-interval", type=int, default=2500)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--out", type=Path, default=OUT_JSON, help=f"raw results (default: {OUT_JSON})")
    ap.add_argument("--keep-runs", type=Path, help="keep the agent's run dirs and every child's output here")
    ap.add_argument("--summary", type=Path, metavar="JSON", help="print the table of saved results and exit")
    args = ap.parse_args()

    if args.summary:
        print(table(summarize(json.loads(args.summary.read_text()))))
        return
    if not args.sb3_python.exists():
        raise SystemExit(
            f"{args.sb3_python} not found; create the SB3 environment:\n"
            "  python3 -m venv .venv-sb3\n"
            "  .venv-sb3/bin/python -m pip install -r scripts/sb3/requirements.txt"
        )
    if not args.agent.exists():
        raise SystemExit(f"{args.agent} not found (cargo build --release -p agent --bin agent, or --agent PATH)")
    os.environ.setdefault("ENV_SERVER_PYTHON", str(ROOT / ".venv" / "bin" / "python"))

    version, commit = agent_version(args.agent)
    systems = [SB3] + [f"agent-{a}" for a in args.algos]
    results = {
        "description": "SB3 DQN vs agent train on CartPole-v1, rl-zoo hyperparameters; scripts/bench_sb3.py",
        "command": shlex.join([Path(sys.executable).name, *sys.argv]),
        "script_commit": repo_commit(),
        "date": f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC",
        "machine": {
            "cpu": machine.cpu_model(),
            "nproc": os.cpu_count(),
            "memory_gib": machine.memory_gib(),
            "loadavg_start": machine.loadavg(),
            "loadavg_end": None,
        },
        "protocol": {
            "env": ENV,
            "steps": args.steps,
            "seeds": args.seeds,
            "eval_interval": args.eval_interval,
            "eval_episodes": args.eval_episodes,
            "systems": systems,
            "order": "interleaved per seed; even seeds in the systems' order, odd seeds reversed",
        },
        "agent": {
            "path": str(args.agent),
            "version": version,
            "commit": commit,
            "sha256": sha256(args.agent),
            "args": args.agent_args,
            "env_server_python": os.environ["ENV_SERVER_PYTHON"],
            "config": {},
        },
        "sb3": {"python": str(args.sb3_python), "threads_flag": args.sb3_threads},
        "runs": [],
    }
    log(f"{version}; systems {systems}, seeds {args.seeds}, {args.steps} steps; out {args.out}")

    with tempfile.TemporaryDirectory(prefix="bench_sb3-") as tmp:
        runs = args.keep_runs or Path(tmp)
        runs.mkdir(parents=True, exist_ok=True)
        for i, seed in enumerate(args.seeds):
            for position, system in enumerate(systems if i % 2 == 0 else systems[::-1]):
                log(f"seed {seed} {system} ... (load {machine.loadavg()})")
                if system == SB3:
                    r = run_sb3(args, seed, runs)
                    results["sb3"].update(
                        versions=r.pop("_versions"),
                        hyperparameters=r.pop("_hyperparameters"),
                        torch_num_threads=r["torch_num_threads"],
                    )
                else:
                    r = run_agent(args, system.removeprefix("agent-"), seed, runs)
                    results["agent"]["config"][system] = r.pop("_config")
                results["runs"].append({**r, "position": position})
                results["machine"]["loadavg_end"] = machine.loadavg()
                results["summary"] = summarize(results)
                write_results(results, args.out)
                inner = "-" if r["inner_wall_s"] is None else f"{r['inner_wall_s']:.1f}"
                log(
                    f"seed {seed} {system}: wall {r['wall_s']:.1f} s (inner {inner} s), "
                    f"final return {r['final_return']:.1f}, {r['steps_per_s']:.0f} steps/s, "
                    f"RSS {r['peak_rss_mib']:.0f} MiB (tree {r['peak_tree_rss_mib']:.0f} MiB)"
                )
    print(table(results["summary"]))
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
