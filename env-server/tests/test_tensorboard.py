"""The agent's TensorBoard event files (agent/src/run/tensorboard.rs, written through
agent/src/run/metrics.rs): a short real training run, then a resumed one, read back with
TensorBoard's own readers and checked against the run's metrics.jsonl."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.compat.proto.event_pb2 import Event
from tensorboard.compat.proto.summary_pb2 import Summary
from tensorboard.compat.tensorflow_stub import errors
from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import PyRecordReader_New
from tensorboard.summary.writer.record_writer import RecordWriter

# The agent, which the Makefile builds (release) before pytest, as it builds the Rust server.
AGENT_BIN = Path(os.environ.get("AGENT_BIN") or Path(__file__).resolve().parents[2] / "target" / "release" / "agent")

STEPS, LOG, EVAL = 3000, 500, 1000
FLAGS = [
    "--set",
    f"log_interval={LOG}",
    "--set",
    f"eval_interval={EVAL}",
    "--set",
    "eval_episodes=2",
    "--set",
    "learning_starts=500",
]


def _agent(*args: str) -> None:
    env = dict(os.environ)
    env.setdefault("ENV_SERVER_PYTHON", sys.executable)  # the embedded server: this venv's
    env.pop("ENV_SERVER_TOKEN", None)
    done = subprocess.run([str(AGENT_BIN), *args], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"agent {' '.join(args)}: {done.returncode}\n{done.stderr[-4000:]}"


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    if not AGENT_BIN.exists():
        pytest.fail(f"no {AGENT_BIN}: cargo build --release -p agent --bin agent (make test does), or set AGENT_BIN")
    run = tmp_path_factory.mktemp("tensorboard") / "run"
    _agent("train", "--algo", "bt-dqn", "--env", "CartPole-v1", "--steps", str(STEPS), "--run-dir", str(run), *FLAGS)
    return run


def _records(run: Path, kind: str) -> list[dict]:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["kind"] == kind]


def _scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})  # 0: keep every point
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _event_files(run: Path) -> list[Path]:
    files = sorted((run / "tb").iterdir())
    assert all(f.name.startswith("events.out.tfevents.") for f in files), files
    return files


def _events(path: Path) -> list[Event]:
    """Every record, through TensorBoard's TFRecord reader, which checks both CRCs of each
    (DataLossError) and that none is cut short; its EventAccumulator only logs those."""
    reader = PyRecordReader_New(str(path).encode(), 0, b"", None)
    events = []
    while True:
        try:
            reader.GetNext()
        except errors.OutOfRangeError:
            return events
        events.append(Event.FromString(reader.record()))


def _same(points: list[tuple[int, float]], records: list[dict], field: str) -> None:
    """The scalars are the records' numbers (as float32), at their steps, in order."""
    expected = [(r["step"], r[field]) for r in records if r.get(field) is not None]
    assert [s for s, _ in points] == [s for s, _ in expected]
    for (_, got), (step, want) in zip(points, expected):
        assert got == pytest.approx(want, rel=1e-6, abs=1e-6), (field, step)


def test_a_run_logs_its_metrics_as_tensorboard_scalars(run):
    (path,) = _event_files(run)
    events = _events(path)
    assert events[0].file_version == "brain.Event:2"
    assert all(e.HasField("summary") for e in events[1:])
    scalars = _scalars(run)
    for tag in (
        "episode/return",
        "episode/length",
        "train/loss",
        "train/mean_q",
        "train/epsilon",
        "train/recent_return",
        "perf/env_steps_per_s",
        "perf/updates_per_s",
        "eval/mean_return",
        "eval/std_return",
    ):
        assert tag in scalars, (tag, sorted(scalars))
    assert not any(t.startswith(("train/actor_loss", "train/noise_scale", "eval/success_rate")) for t in scalars), (
        "DQN on CartPole has no actor, noise or success"
    )

    episodes = _records(run, "episode")
    assert len(episodes) >= 5
    _same(scalars["episode/return"], episodes, "return")
    _same(scalars["episode/length"], episodes, "length")
    assert all(0 < s <= STEPS and 1 <= v <= 500 for s, v in scalars["episode/return"])

    intervals = _records(run, "interval")
    assert [s for s, _ in scalars["perf/env_steps_per_s"]] == list(range(LOG, STEPS + 1, LOG))
    assert all(v > 0 for _, v in scalars["perf/env_steps_per_s"])
    _same(scalars["train/loss"], intervals, "loss")  # null before learning starts: skipped
    losses = [v for _, v in scalars["train/loss"]]
    assert losses and all(math.isfinite(v) and v >= 0 for v in losses)
    assert all(0 <= v <= 1 for _, v in scalars["train/epsilon"])

    evals = _records(run, "eval")
    _same(scalars["eval/mean_return"], evals, "mean_return")
    assert {s for s, _ in scalars["eval/mean_return"]} >= {EVAL, 2 * EVAL, STEPS}
    assert all(1 <= v <= 500 for _, v in scalars["eval/mean_return"])


def test_a_resumed_run_drops_what_a_killed_one_logged_after_its_checkpoint(run):
    """Goes on with the run of the test above (so runs after it)."""
    # As if the process had gone on past its last checkpoint (STEPS) and been killed there,
    # in the middle of writing a record.
    (first,) = _event_files(run)
    stale = Event(
        step=STEPS + 200,
        wall_time=1.0,
        summary=Summary(
            value=[
                Summary.Value(tag="episode/return", simple_value=-1.0),
                Summary.Value(tag="perf/env_steps_per_s", simple_value=-1.0),
            ]
        ),
    )
    with first.open("ab") as f:
        RecordWriter(f).write(stale.SerializeToString())
        f.write(stale.SerializeToString()[:7])
    with (run / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"kind": "episode", "step": STEPS + 200, "return": -1.0}) + "\n")

    more = STEPS + LOG
    _agent("train", "--resume", str(run), "--steps", str(more))
    files = _event_files(run)
    assert files[0] == first and len(files) == 2, "a resumed run adds a file"
    assert max(e.step for e in _events(first)) <= STEPS
    assert _events(files[1])[0].file_version == "brain.Event:2"
    assert min(e.step for e in _events(files[1])[1:]) > STEPS

    scalars = _scalars(run)
    episodes = _records(run, "episode")
    assert all(r["return"] > 0 for r in episodes)
    _same(scalars["episode/return"], episodes, "return")
    assert [s for s, _ in scalars["perf/env_steps_per_s"]] == list(range(LOG, more + 1, LOG))
