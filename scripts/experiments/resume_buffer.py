"""What a resumed run gains from the replay buffer in its checkpoint: BT DQN on
CartPole-v1 (the tuned defaults), 50,000 steps (the main job), per seed

- `uninterrupted`: one run to 50,000 steps;
- `resumed-buffer`: the same run with `checkpoint_buffer = true`, killed
  (SIGKILL) once its checkpoint at 25,000 steps is written, then resumed
  with `--resume` (the buffer restored, learning goes on at once);
- `resumed-refill`: a copy of that killed run without the buffer file,
  resumed (the buffer refills to `learning_starts` before learning again).

Writes docs/results/resume-buffer.json (every run's eval records), the plot
docs/results/resume-buffer.png and the "Resume with the replay buffer"
section of docs/EARLIER_RESULTS.md.

Usage (from the repository root; at most two runs at once):

    .venv/bin/python scripts/experiments/resume_buffer.py --seeds 0 1 2 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import sweep
from sweep import AGENT, RESULTS_DIR, ROOT, log, records

SCRIPT = "scripts/experiments/resume_buffer.py"
STEPS, KILL_AT = 50_000, 25_000
VARIANTS = ("uninterrupted", "resumed-buffer", "resumed-refill")
SETS = ["checkpoint_interval=5000"]


def train(run: Path, extra: list[str]) -> None:
    with open(run.parent / f"{run.name}.log", "a") as logf:
        subprocess.run([str(AGENT), "train", *extra], cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT, check=True)


def start(seed: int, run: Path, buffer: bool) -> list[str]:
    sets = SETS + [f"checkpoint_buffer={'true' if buffer else 'false'}"]
    return [
        "--algo",
        "bt-dqn",
        "--env",
        "CartPole-v1",
        "--steps",
        str(STEPS),
        "--seed",
        str(seed),
        "--run-dir",
        str(run),
        *[a for s in sets for a in ("--set", s)],
    ]


def killed_at(run: Path, seed: int) -> None:
    """Trains until the checkpoint at KILL_AT is complete, then SIGKILLs the agent."""
    want = f"step-{KILL_AT:010d}"
    with open(run.parent / f"{run.name}.log", "a") as logf:
        agent = subprocess.Popen(
            [str(AGENT), "train", *start(seed, run, True)], cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT
        )
        pointer = run / "checkpoints" / "latest"
        while not (pointer.exists() and pointer.read_text().strip() == want):
            if agent.poll() is not None:
                raise RuntimeError(f"{run} ended before its checkpoint at {KILL_AT}")
            time.sleep(0.05)
        agent.kill()
        agent.wait()


def seed_runs(seed: int, out: Path) -> None:
    base = out / f"seed{seed}"
    base.mkdir(parents=True, exist_ok=True)
    full = base / "uninterrupted"
    if not (full / "done").exists():
        shutil.rmtree(full, ignore_errors=True)
        train(full, start(seed, full, False))
        (full / "done").touch()
    buffered, refill = base / "resumed-buffer", base / "resumed-refill"
    if not ((buffered / "done").exists() and (refill / "done").exists()):
        for d in (buffered, refill):
            shutil.rmtree(d, ignore_errors=True)
        killed_at(buffered, seed)
        shutil.copytree(buffered, refill)
        (sweep.latest_checkpoint(refill) / "replay.safetensors").unlink()
        for d in (buffered, refill):
            train(d, ["--resume", str(d)])
            (d / "done").touch()


def summary(run: Path) -> dict:
    evals = records(run, "eval")
    returns = [e["mean_return"] for e in evals]
    after = [e["mean_return"] for e in evals if e["step"] > KILL_AT]
    return {
        "final": returns[-1],
        "after_kill": statistics.fmean(after),
        "evals": [{"step": e["step"], "mean_return": e["mean_return"]} for e in evals],
    }


def spread(xs: list[float]) -> float:
    return statistics.stdev(xs) if len(xs) > 1 else 0.0


def plot(results: dict) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for variant, color in zip(VARIANTS, ("tab:blue", "tab:green", "tab:red")):
        curves = [{e["step"]: e["mean_return"] for e in seed[variant]["evals"]} for seed in results.values()]
        steps = sorted(set.intersection(*(set(c) for c in curves)))
        mean = [statistics.fmean(c[st] for c in curves) for st in steps]
        sd = [spread([c[st] for c in curves]) for st in steps]
        ax.plot(steps, mean, color=color, marker="o", ms=3, label=variant)
        ax.fill_between(
            steps, [m - d for m, d in zip(mean, sd)], [m + d for m, d in zip(mean, sd)], color=color, alpha=0.15
        )
    ax.axvline(KILL_AT, color="grey", ls="--", lw=0.8)
    ax.set_xlabel("env steps")
    ax.set_ylabel("greedy eval return (20 episodes)")
    ax.set_title(f"BT DQN on CartPole-v1, killed at {KILL_AT:,} and resumed (mean ± std over {len(results)} seeds)")
    ax.legend(fontsize=8)
    return sweep.save_figure(fig, "resume-buffer", dpi=110)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "resume-buffer")
    a = p.parse_args()
    if not AGENT.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "agent"], cwd=ROOT, check=True)
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        list(pool.map(lambda s: seed_runs(s, a.out), a.seeds))
    results = {str(s): {v: summary(a.out / f"seed{s}" / v) for v in VARIANTS} for s in a.seeds}
    (RESULTS_DIR / "resume-buffer.json").write_text(
        json.dumps(
            {
                "task": f"bt-dqn on CartPole-v1, {STEPS} steps, killed at {KILL_AT}",
                "seeds": a.seeds,
                "binary": sweep.agent_version(),
                "results": results,
            },
            indent=1,
        )
        + "\n"
    )
    log(f"wrote {RESULTS_DIR / 'resume-buffer.json'} and {plot(results)}")
    rows = [
        "| seed | " + " | ".join(f"{v}: final / mean after {KILL_AT:,}" for v in VARIANTS) + " |",
        "|---|" + "---|" * len(VARIANTS),
    ]
    for s in a.seeds:
        cells = [f"{results[str(s)][v]['final']:.1f} / {results[str(s)][v]['after_kill']:.1f}" for v in VARIANTS]
        rows.append(f"| {s} | " + " | ".join(cells) + " |")
    means = [
        f"{statistics.fmean(results[str(s)][v]['final'] for s in a.seeds):.1f} / "
        f"{statistics.fmean(results[str(s)][v]['after_kill'] for s in a.seeds):.1f}"
        for v in VARIANTS
    ]
    rows.append("| mean | " + " | ".join(means) + " |")
    after = {v: [results[str(s)][v]["after_kill"] for s in a.seeds] for v in VARIANTS}
    body = [
        "## Resume with the replay buffer",
        "",
        f"BT DQN on CartPole-v1 (tuned defaults: buffer 100,000, learning starts 1,000, 20-episode "
        f"greedy evaluations every 2,500 steps), {STEPS:,} steps. `resumed-buffer`: the run with "
        f"`checkpoint_buffer = true`, SIGKILLed once its checkpoint at {KILL_AT:,} steps was written, "
        "then `--resume`d with the buffer restored; `resumed-refill`: the same killed run resumed "
        "without the buffer file (it refills 1,000 transitions before learning again). Greedy "
        f"evaluation return: the final one, and the mean of the evaluations after {KILL_AT:,} "
        f"(up to {KILL_AT:,} the three runs of a seed are the same run, bit for bit); raw numbers "
        "in [results/resume-buffer.json](results/resume-buffer.json).",
        "",
        *rows,
        "",
        "![resume](results/resume-buffer.png)",
        "",
        f"Reading: up to {KILL_AT:,} steps the three runs of a seed are one run; after it they part, "
        "since a resumed run starts new episodes (the envs' states are not in a checkpoint), so "
        "even the run with its buffer is not the uninterrupted one step for step. Mean greedy "
        f"return after {KILL_AT:,} (mean ± std over seeds): "
        + "; ".join(f"{v} {statistics.fmean(after[v]):.0f} ± {spread(after[v]):.0f}" for v in VARIANTS)
        + ". A difference between the variants smaller than the spread between seeds is not "
        "one this experiment can tell.",
        "",
        f"- Reproduce: `.venv/bin/python {SCRIPT} --seeds {' '.join(map(str, a.seeds))} --jobs 2`.",
        f"- Binary: {sweep.agent_version()}; machine: {sweep.machine_line()}.",
    ]
    sweep.write_section("resume-buffer", SCRIPT, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
