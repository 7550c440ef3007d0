#!/usr/bin/env python3
"""Agent benchmarks, side by side in one run; writes the "agent" section of
docs/BENCHMARKS.md (tables, commands, machine) and the raw results to
docs/results/bench-agent.json, which the section links.

1. The learner's update step (Table I MLP 4-256-256-2, batch 64, Adam, Huber,
   soft target update) and batch-1 greedy action latency: candle
   (`cargo bench -p agent --bench learner`) against PyTorch
   (`scripts/bench_learner_torch.py`, plain and fused Adam), one thread each,
   in interleaved rounds.
2. `agent train` env steps per second on CartPole-v1 with K = 1, 4, 16 actors:
   one vector instance of K copies on the server `train` starts, and K copies
   spread over two server processes (`--env-url` twice); each with the learner
   off (collection only: `learning_starts` beyond the run) and with the tuned
   CartPole learner: 128 updates per 256 vector steps (its default: with K
   actors, 1/K of the updates per transition), and 128 updates per 256
   transitions (`train_freq` = 256 / K: the same updates per transition as
   K = 1).

    .venv/bin/python scripts/bench_agent.py [--rounds 3] [--torch-python PATH]
    .venv/bin/python scripts/bench_agent.py --from-json docs/results/bench-agent.json
                          # rewrite the section from saved results, measuring nothing

PyTorch is not a project dependency: point `--torch-python` (or
$TORCH_PYTHON) at an interpreter that has it; without one the PyTorch rows
are left out.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import doc_sections  # scripts/doc_sections.py
import machine  # scripts/machine.py

ROOT = Path(__file__).resolve().parent.parent
#: $AGENT_BIN picks another agent binary (then `train` is not rebuilt).
AGENT = Path(os.environ.get("AGENT_BIN", ROOT / "target" / "release" / "agent"))
PYTHON = ROOT / ".venv" / "bin" / "python"
OUT_MD = ROOT / "docs" / "BENCHMARKS.md"
#: The raw results; the page links them instead of holding them.
OUT_JSON = ROOT / "docs" / "results" / "bench-agent.json"
LINE = re.compile(r"^(update \(batch 64\)|greedy \(batch 1\))\s+p50\s+([\d.]+) us\s+mean\s+([\d.]+) us")
ACTORS = (1, 4, 16)
#: Env steps per train run, per K (more copies step faster).
STEPS = {1: 12_000, 4: 30_000, 16: 80_000}
#: How the learner runs beside the actors.
LEARNERS = ("collect", "learn per round", "learn per step")
#: The tuned CartPole learner: this many updates every TRAIN_FREQ vector steps.
TRAIN_FREQ, GRADIENT_STEPS = 256, 128


def run_steps(k: int, learner: str) -> int:
    """Env steps of one benchmark run: ten intervals, each of several training rounds."""
    if learner == "learn per round":
        return 40 * TRAIN_FREQ * k
    return STEPS[k] // (4 if learner == "learn per step" else 1)


def log(msg: str) -> None:
    print(f"[bench_agent] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- learner


def parse(out: str) -> dict:
    rows = {}
    for line in out.splitlines():
        m = LINE.match(line.strip())
        if m:
            rows[m.group(1).split()[0]] = {"p50_us": float(m.group(2)), "mean_us": float(m.group(3))}
    return rows


def learner(rounds: int, torch_python: str | None) -> dict:
    env = {**os.environ, "RAYON_NUM_THREADS": "1"}
    # Built once; the rounds run the executable itself.
    built = subprocess.run(
        ["cargo", "bench", "-p", "agent", "--bench", "learner", "--no-run", "--message-format=json"],
        cwd=ROOT,
        check=True,
        env=env,
        capture_output=True,
        text=True,
    ).stdout
    exe = next(
        m["executable"]
        for m in map(json.loads, built.splitlines())
        if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "learner"
    )
    kinds = {"candle": [exe, "--bench"]}
    if torch_python:
        torch = [torch_python, str(ROOT / "scripts" / "bench_learner_torch.py"), "--threads", "1"]
        kinds["torch"] = torch
        kinds["torch fused"] = torch + ["--fused"]
    res: dict[str, list[dict]] = {k: [] for k in kinds}
    for r in range(rounds):
        for kind, cmd in kinds.items():
            out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout
            res[kind].append(parse(out))
            log(f"round {r + 1} {kind}: {res[kind][-1]}")
    return res


def torch_version(torch_python: str) -> str:
    return subprocess.run(
        [torch_python, "-c", "import torch; print(torch.__version__)"], capture_output=True, text=True
    ).stdout.strip()


# --------------------------------------------------------------------------- actors


def start_servers(n: int) -> tuple[list[subprocess.Popen], list[str]]:
    procs, urls = [], []
    for _ in range(n):
        p = subprocess.Popen(
            [str(PYTHON), "-m", "env_server", "serve", "--port", "0", "--log-level", "warning"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        line = p.stdout.readline()
        m = re.search(r"listening on (http://\S+)", line)
        if not m:
            p.kill()
            raise RuntimeError(f"env-server did not start: {line!r}")
        procs.append(p)
        urls.append(m.group(1))
    return procs, urls


def train_rate(k: int, learner: str, urls: list[str], tmp: Path) -> float:
    """Env steps/s over the run's logging intervals but the first (warm-up)."""
    steps = run_steps(k, learner)
    run_dir = tmp / f"k{k}-{learner.replace(' ', '-')}-{len(urls)}"
    cmd = [
        str(AGENT),
        "train",
        "--algo",
        "dqn",
        "--env",
        "CartPole-v1",
        "--actors",
        str(k),
        "--steps",
        str(steps),
        "--seed",
        "0",
        "--run-dir",
        str(run_dir),
        "--set",
        "eval_interval=0",
        "--set",
        "eval_episodes=1",
        "--set",
        "checkpoint_interval=0",
        "--set",
        f"log_interval={steps // 10}",
    ]
    if learner == "collect":
        cmd += ["--set", f"learning_starts={steps + 1}"]
    elif learner == "learn per step":
        cmd += ["--set", f"train_freq={TRAIN_FREQ // k}"]
    for u in urls:
        cmd += ["--env-url", u]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    records = [
        json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if '"kind":"interval"' in line
    ]
    steps = [b["step"] - a["step"] for a, b in zip(records, records[1:])]
    seconds = [n / r["env_steps_per_s"] for n, r in zip(steps, records[1:])]
    return sum(steps) / sum(seconds)


def actors(rounds: int) -> dict:
    res: dict[str, list[float]] = {}
    procs, urls = start_servers(2)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(rounds):
                for learner in LEARNERS:
                    for k in ACTORS:
                        for servers in ("embedded", "two servers"):
                            key = f"{k}|{learner}|{servers}"
                            rate = train_rate(k, learner, [] if servers == "embedded" else urls, Path(tmp))
                            res.setdefault(key, []).append(rate)
                            log(f"round {r + 1} K={k} {key}: {rate:,.0f} steps/s")
                shutil.rmtree(tmp, ignore_errors=True)
                Path(tmp).mkdir(exist_ok=True)
    finally:
        for p in procs:
            p.terminate()
    return res


# --------------------------------------------------------------------------- report


def med(xs) -> float:
    return statistics.median(xs)


def machine_info(rounds: int, torch_ver: str | None, load: tuple) -> dict:
    """What the section says about the run, kept with the raw results."""
    return {
        "date": f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC",
        "cpu": machine.cpu_model(),
        "nproc": os.cpu_count(),
        "loadavg_start": load[0],
        "loadavg_end": load[1],
        "torch": torch_ver,
        "rounds": rounds,
    }


def write(results: dict, out: Path = OUT_MD, json_path: Path = OUT_JSON) -> None:
    """Rewrite the section in `out` from `results`, linking the raw results at `json_path`."""
    m, lr, ac = results["machine"], results["learner"], results["actors"]
    rounds, torch_ver = m["rounds"], m["torch"]
    L = [
        "## Agent: learner step against PyTorch, and actor scaling",
        "",
        "Written by `scripts/bench_agent.py`; do not edit by hand.",
        "",
        f"- date: {m['date']}; {m['cpu']}, "
        f"nproc = {m['nproc']}; load average at the start {m['loadavg_start']}, at the end {m['loadavg_end']}",
        "- reproduce: `.venv/bin/python scripts/bench_agent.py"
        + (f" --rounds {rounds}" if rounds != 3 else "")
        + " --torch-python /path/to/python-with-torch` (builds `cargo bench -p agent --bench learner`; "
        "`make` targets build `target/release/agent`)",
    ]
    if float(m["loadavg_start"].split()[0]) > (m["nproc"] or 1):
        L.append(
            "- **The machine was loaded (load average above the core count): these figures are "
            "noisy, PyTorch's more than ours; rerun on a quiet machine before trusting a ratio.**"
        )
    L.append("")
    L += [
        "### Learner (one thread each, `RAYON_NUM_THREADS=1` and `torch.set_num_threads(1)`)",
        "",
        f"Medians over {rounds} interleaved rounds of each round's p50; torch {torch_ver or 'not run'}.",
        "",
        "| | candle (ours) | PyTorch Adam | PyTorch fused Adam | ours / PyTorch (best of the two) |",
        "|---|---:|---:|---:|---:|",
    ]
    for row, label in (("update", "update step, batch 64 (µs)"), ("greedy", "greedy action, batch 1 (µs)")):
        c = med([r[row]["p50_us"] for r in lr["candle"]])
        torches = [k for k in ("torch", "torch fused") if k in lr]
        t = [med([r[row]["p50_us"] for r in lr[k]]) for k in torches]
        # Within each round: ours over the faster PyTorch variant.
        ratios = (
            [rc[row]["p50_us"] / min(lr[k][i][row]["p50_us"] for k in torches) for i, rc in enumerate(lr["candle"])]
            if torches
            else []
        )
        cells = [f"{c:.1f}"] + [f"{x:.1f}" for x in t] + ["—"] * (2 - len(t))
        ratio = f"{med(ratios):.2f}x (rounds {min(ratios):.2f}-{max(ratios):.2f})" if ratios else "—"
        L.append(f"| {label} | " + " | ".join(cells) + f" | {ratio} |")
        if row == "update":
            update_ratio = med(ratios) if ratios else None
    L += [
        "",
        "Target: the learner step at most 0.8x PyTorch's time"
        + (f": **{'met' if update_ratio <= 0.8 else 'not met'}**." if update_ratio else "."),
        "",
    ]

    L += [
        "### `agent train` env steps per second, CartPole-v1, K actors",
        "",
        f"Median over {rounds} rounds of each run's rate (env steps over seconds of its "
        "`metrics.jsonl` intervals, the first one, warm-up, dropped). *embedded*: the one server "
        "`train` starts, one vector instance of K copies (sync). *two servers*: two `env_server serve` "
        "processes given as `--env-url` twice, K/2 copies on each, stepped concurrently. *collect*: no "
        "learner (`learning_starts` past the run). *learn per round*: the tuned CartPole learner as "
        f"`train` runs it, {GRADIENT_STEPS} updates every {TRAIN_FREQ} vector steps (`train_freq` counts "
        "steps of all K actors, as Stable-Baselines3 counts it with vector envs and as Algorithm 1's "
        "loop adds one transition per actor between updates): with K actors the learner does 1/K of "
        f"the updates per transition. *learn per step*: `train_freq` = {TRAIN_FREQ} / K, so "
        f"{GRADIENT_STEPS} updates every {TRAIN_FREQ} transitions whatever K. Steps per run: "
        + "; ".join(
            f"{learner}: " + ", ".join(f"K={k} {run_steps(k, learner):,}" for k in ACTORS) for learner in LEARNERS
        )
        + ".",
        "",
        "| learner | servers | " + " | ".join(f"K={k}" for k in ACTORS) + " | K=16 / K=1 |",
        "|---|---|" + "---:|" * (len(ACTORS) + 1),
    ]
    for learner in LEARNERS:
        for servers in ("embedded", "two servers"):
            rates = [med(ac[f"{k}|{learner}|{servers}"]) for k in ACTORS]
            L.append(
                f"| {learner} | {servers} | "
                + " | ".join(f"{r:,.0f}" for r in rates)
                + f" | {rates[-1] / rates[0]:.1f}x |"
            )

    def best(learner: str) -> float:
        return max(med(ac[f"16|{learner}|{s}"]) / med(ac[f"1|{learner}|{s}"]) for s in ("embedded", "two servers"))

    verdict = ", ".join(
        f"{learner} {best(learner):.1f}x (**{'met' if best(learner) >= 4 else 'not met'}**)" for learner in LEARNERS
    )
    L += [
        "",
        f"Target: 16 actors at least 4x the steps per second of 1 actor: {verdict}. As `train` "
        "runs (per round) the learner's cost per transition falls with K, so the actors' extra "
        "throughput reaches the run; with the updates per transition held fixed (per step) the "
        "update time per env step is fixed too and more actors only shrink the env's share of the "
        "time (Amdahl: the learner and the actors take turns on one thread). What per round costs in "
        'learning is in docs/AGENT.md ("K actors").',
        "",
    ]
    link = Path(os.path.relpath(json_path, out.parent)).as_posix()
    L += [f"Raw results (every round of every run): [{link}]({link}).", ""]
    doc_sections.write_section(out, "agent-bench", "scripts/bench_agent.py", L, doc_sections.BENCHMARKS_INTRO)
    log(f"wrote {out}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument(
        "--torch-python",
        default=os.environ.get("TORCH_PYTHON"),
        help="a Python with torch installed (default $TORCH_PYTHON)",
    )
    ap.add_argument("--out", type=Path, default=OUT_MD, help="the page to write (default: %(default)s)")
    ap.add_argument(
        "--json", type=Path, default=OUT_JSON, help="the raw results, linked from the page (default: %(default)s)"
    )
    doc_sections.add_from_json(ap)
    args = ap.parse_args()
    if args.from_json:
        results = doc_sections.read_results(args.from_json, args.json)
        write(results, args.out, args.json)
        return 0
    if args.torch_python and not shutil.which(args.torch_python) and not Path(args.torch_python).exists():
        log(f"{args.torch_python} not found; PyTorch rows left out")
        args.torch_python = None
    if "AGENT_BIN" not in os.environ:
        subprocess.run(["cargo", "build", "--release", "-p", "agent"], cwd=ROOT, check=True, capture_output=True)
    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    lr = learner(args.rounds, args.torch_python)
    ac = actors(args.rounds)
    load1 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    torch_ver = torch_version(args.torch_python) if args.torch_python else None
    results = {"machine": machine_info(args.rounds, torch_ver, (load0, load1)), "learner": lr, "actors": ac}
    doc_sections.write_results(results, args.json)
    write(results, args.out, args.json)
    log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
