#!/usr/bin/env python3
"""Benchmark: where a whole `agent train` run's wall time goes, with and
without acting overlapped with learning, against the time of its updates.

Each task runs in each mode, `OVERLAP:THREADS` (`--overlap` and the
learner's `RAYON_NUM_THREADS`; default `off:1 on:1`), and given
`--old-agent` with another binary too (its wall time alone is kept),
interleaved round by round on the same machine. Every run's `timing`
record (metrics.jsonl) is kept raw in the JSON; the page shows per task and
mode the median wall time, its parts, and the ratio of the wall to the
updates alone: the `update` part of the synchronous runs of the same round
(the same number of updates of the same net, timed inside the run).

    .venv/bin/python scripts/bench_run.py [--tasks cartpole pendulum grasp] [--rounds 3]
        [--modes off:1 on:1 on:2] [--agent target/release/agent] [--old-agent OLD]
        [--json docs/results/run-breakdown.json]

Writes its section of docs/BENCHMARKS.md ("Whole runs: the time breakdown").
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import machine  # noqa: E402
from doc_sections import write_section  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: The pixel grasp's BT DDPG recipe (scripts/experiments/returns.py, grasp-ddpg).
GRASP = [
    "--preset",
    "robotic-grasping",
    "--algo",
    "bt-ddpg",
    "--episodes",
    "0",
    *[
        a
        for s in (
            "pixel_size=64",
            "batch_size=32",
            "buffer_size=50000",
            "env_kwargs={ observe_block = false, block_range = 0.05 }",
            "shared_encoder=true",
            "head_norm=true",
            "random_shift=4",
            "actor_lr=1e-4",
            "noise_sigma=1.0",
            "noise_sigma_final=0.1",
            "noise_fraction=0.25",
        )
        for a in ("--set", s)
    ],
]
#: name -> (what, arguments after `train --seed S`); the tuned defaults unless said.
TASKS = {
    "cartpole": (
        "CartPole-v1, BT DQN, 50,000 steps (the main job)",
        ["--algo", "bt-dqn", "--env", "CartPole-v1", "--steps", "50000"],
    ),
    "pendulum": (
        "Pendulum-v1, BT DDPG, 20,000 steps",
        ["--algo", "bt-ddpg", "--env", "Pendulum-v1", "--steps", "20000"],
    ),
    "grasp": (
        "RobotGrasp-v0 from 64x64 pixels, BT DDPG (grasp-ddpg), 4,000 steps, one evaluation",
        [*GRASP, "--steps", "4000", "--set", "eval_interval=0", "--set", "checkpoint_interval=0"],
    ),
}
NESTED = ("env_http", "optimizer", "target_update")


def run(agent: Path, args: list[str], seed: int, mode: str | None, out: Path) -> dict:
    run_dir = out / f"run-{time.time_ns()}"
    cmd = [str(agent), "train", "--seed", str(seed), "--run-dir", str(run_dir), *args]
    env = {**os.environ, "RUST_LOG": "warn"}
    if mode:
        overlap, threads = mode.split(":")
        cmd += ["--overlap", overlap]
        env["RAYON_NUM_THREADS"] = threads
    load = machine.loadavg()
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    wall = time.perf_counter() - t
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    timing = next((r for r in records if r["kind"] == "timing"), None)
    evals = [(r["step"], r["mean_return"]) for r in records if r["kind"] == "eval"]
    return {
        "seed": seed,
        "mode": mode,
        "process_wall_s": wall,
        "timing": timing,
        "evals": evals,
        "load_before": load,
        "load_after": machine.loadavg(),
    }


def median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def table(results: dict) -> list[str]:
    lines = []
    modes = results["modes"]
    heads = {m: f"`--overlap {m.split(':')[0]}`, {m.split(':')[1]} learner thread(s)" for m in modes}
    for task in results["tasks"].values():
        by = {m: [r for r in task["runs"] if r["mode"] == m] for m in modes}
        old = [r for r in task["runs"] if r["mode"] is None]

        def t(m, key, by=by):
            return [r["timing"][key] for r in by[m]]

        def part(m, p, by=by):
            return median([r["timing"].get("parts", {}).get(p, 0.0) for r in by[m]])

        lines += [
            f"### {task['what']}",
            "",
            "| | " + " | ".join(heads[m] for m in modes) + " |",
            "|---|" + "---:|" * len(modes),
        ]
        # The updates alone: the first synchronous mode's update part, round by round.
        sync = next((m for m in modes if m.startswith("off")), None)
        upd = [r["timing"]["parts"]["update"] for r in by[sync]] if sync else []
        lines.append(
            f"| wall (median of {results['rounds']}) | "
            + " | ".join(f"{median(t(m, 'wall_s')):.1f} s" for m in modes)
            + " |"
        )
        if upd:
            lines.append(
                f"| wall / updates alone ({median(upd):.1f} s, `{sync}`) | "
                + " | ".join(f"{median([w / u for w, u in zip(t(m, 'wall_s'), upd)]):.2f}x" for m in modes)
                + " |"
            )
        names: list[str] = []
        for m in modes:
            for r in by[m][:1]:
                names += [p for p in [*r["timing"]["parts"], *r["timing"].get("learner", {})] if p not in names]
        for p in names:
            cells = []
            for m in modes:
                r0 = by[m][0]["timing"]
                if p in r0["parts"]:
                    cells.append(f"{part(m, p):.2f} s")
                elif p in r0.get("learner", {}):
                    cells.append(f"({median([r['timing']['learner'][p] for r in by[m]]):.2f} s, learner thread)")
                else:
                    cells.append("-")
            label = f"&nbsp;&nbsp;of which {p}" if p in NESTED else p
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("| other | " + " | ".join(f"{median(t(m, 'other_s')):.2f} s" for m in modes) + " |")
        lines.append(
            "| learner thread busy | "
            + " | ".join(
                f"{100 * median(t(m, 'learner_busy')):.0f}% of the wall" if m.startswith("on") else "-" for m in modes
            )
            + " |"
        )
        final = lambda rs: ", ".join(f"{r['evals'][-1][1]:.0f}" if r["evals"] else "-" for r in rs)  # noqa: E731
        lines.append("| final greedy return, per round | " + " | ".join(final(by[m]) for m in modes) + " |")
        if old:
            lines.append(
                f"| the `--old-agent` binary's wall | {median([r['process_wall_s'] for r in old]):.1f} s |"
                + " |" * (len(modes) - 1)
            )
        lines.append("")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["off:1", "on:1"], help="OVERLAP:THREADS each")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--agent", type=Path, default=ROOT / "target" / "release" / "agent")
    ap.add_argument("--old-agent", type=Path, help="another binary, timed beside (wall only)")
    ap.add_argument("--json", type=Path, default=ROOT / "docs" / "results" / "run-breakdown.json")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "BENCHMARKS.md")
    args = ap.parse_args()
    os.environ.setdefault("ENV_SERVER_PYTHON", str(ROOT / ".venv" / "bin" / "python"))
    version = subprocess.run([str(args.agent), "--version"], capture_output=True, text=True).stdout.strip()
    results = {
        "agent": version,
        "cpu": machine.cpu_model(),
        "cores": os.cpu_count(),
        "command": " ".join(["scripts/bench_run.py", *sys.argv[1:]]),
        "modes": args.modes,
        "rounds": args.rounds,
        "tasks": {},
    }
    with tempfile.TemporaryDirectory(prefix="bench-run-") as tmp:
        for name in args.tasks:
            what, targs = TASKS[name]
            runs = []
            for r in range(args.rounds):
                for mode in args.modes:
                    runs.append(run(args.agent, targs, args.seed + r, mode, Path(tmp)))
                    t = runs[-1]["timing"]
                    print(f"{name} round {r} {mode}: wall {t['wall_s']:.1f} s", flush=True)
                if args.old_agent:
                    try:
                        runs.append(run(args.old_agent, targs, args.seed + r, None, Path(tmp)))
                    except subprocess.CalledProcessError as e:
                        print(f"{name} round {r}: the --old-agent binary failed ({e})", flush=True)
            results["tasks"][name] = {"what": what, "args": targs, "runs": runs}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    lines = [
        f"`{results['command']}` on {results['cpu']} ({results['cores']} cores), "
        f"{version}; raw records in `{args.json.relative_to(ROOT)}`. Each round runs the "
        "modes back to back with the same seed (round r: seed r); the loads are in the JSON.",
        "",
        *table(results),
    ]
    write_section(args.doc, "run-breakdown", "scripts/bench_run.py", lines, "# Benchmarks\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
