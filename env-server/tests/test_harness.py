"""scripts/experiments/harness.py on synthetic experiments in a tmp dir: the
record an SB3 arm writes (from a stand-in interpreter that prints a canned
run.py JSON, so no torch), the tuning rule, and what load() refuses."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts" / "experiments"))
import harness  # noqa: E402

#: The shape of scripts/sb3/run.py's JSON line (numbers from a 3000-step run).
CANNED = {
    "system": "sb3-dqn", "algo": "dqn", "env": "CartPole-v1", "seed": 3, "steps": 3000, "episodes": 109,
    "updates": 1024, "final_return": 163.7,
    "evals": [{"step": 1000, "mean": 13.3, "returns": [13.0, 14.0, 13.0]},
              {"step": 2000, "mean": 179.7, "returns": [121.0, 198.0, 220.0]},
              {"step": 3000, "mean": 163.7, "returns": [152.0, 167.0, 172.0]}],
    "inner_wall_s": 20.0, "import_s": 2.2, "setup_s": 1.7, "learn_s": 16.1, "eval_s": 0.5, "peak_rss_mib": 704.9,
    "torch_num_threads": 2, "device": "cpu",
    "versions": {"python": "3.11.7", "torch": "2.16.0", "stable_baselines3": "2.9.2", "gymnasium": "1.4.0"},
    "hyperparameters": {"learning_rate": 0.0023, "batch_size": 64, "policy_kwargs": {"net_arch": [256, 256]}},
}
TASK = """
[tasks.cartpole]
env = "CartPole-v1"
steps = 3000
eval_interval = 1000
eval_episodes = 3
random = 23.4
reference = 500.0
"""


@pytest.fixture
def tmp_exp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """harness.DEFS and harness.RECORDS in tmp_path; write experiment files into the result."""
    (tmp_path / "defs").mkdir()
    monkeypatch.setattr(harness, "DEFS", tmp_path / "defs")
    monkeypatch.setattr(harness, "RECORDS", tmp_path / "runs")
    return tmp_path / "defs"


def run_args(name: str, sb3_python: Path) -> argparse.Namespace:
    return argparse.Namespace(name=name, jobs=1, agent=Path("/nonexistent/agent"), sb3_python=sb3_python)


def test_an_sb3_arm_writes_a_record_of_the_agents_shape(tmp_exp: Path, tmp_path: Path) -> None:
    (tmp_exp / "x.toml").write_text('about = "x"\neval_seeds = [3]\n' + TASK
                                    + 'arms = { sb3 = { sb3 = "dqn", threads = 1 } }\n')
    canned = tmp_path / "canned.json"
    canned.write_text(json.dumps(CANNED) + "\n")
    python = tmp_path / "python"  # stands in for the SB3 environment's interpreter
    python.write_text(f'#!/bin/sh\necho "$@" > {tmp_path}/argv\necho "torch says hello" >&2\ncat {canned}\n')
    python.chmod(0o755)

    assert harness.run_cmd(run_args("x", python)) == 0

    argv = (tmp_path / "argv").read_text().split()
    assert argv[0] == str(ROOT / "scripts" / "sb3" / "run.py")
    assert argv[1:] == ["--algo", "dqn", "--env", "CartPole-v1", "--seed", "3", "--steps", "3000",
                        "--eval-interval", "1000", "--eval-episodes", "3", "--threads", "1"]
    rec = json.loads((tmp_path / "runs" / "x" / "cartpole-sb3-seed3.json").read_text())
    agent_rec = json.loads(next((ROOT / "docs" / "results" / "runs" / "overlap").glob("*.json")).read_text())
    # The agent's fields less its own (agent, config), SB3's in their place, and the cost of both kinds.
    assert set(rec) == set(agent_rec) - {"agent", "config"} | {"sb3", "versions", "hyperparameters",
                                                                "outer_wall_s", "peak_rss_mib", "env_steps_per_s"}
    assert (rec["experiment"], rec["task"], rec["arm"], rec["seed"], rec["steps"]) == ("x", "cartpole", "sb3", 3, 3000)
    assert rec["sb3"] == "sb3-dqn" and rec["versions"]["stable_baselines3"] == "2.9.2"
    assert rec["command"] == ["scripts/sb3/run.py", *argv[1:]]
    assert rec["evals"] == [{**e, "success_rate": None} for e in CANNED["evals"]]
    assert rec["hyperparameters"] == CANNED["hyperparameters"]
    assert rec["config_sha256"] == hashlib.sha256(
        json.dumps(CANNED["hyperparameters"], sort_keys=True).encode()).hexdigest()
    assert rec["wall_s"] == 20.0 and rec["env_steps_per_s"] == 150.0
    assert rec["outer_wall_s"] > 0 and rec["peak_rss_mib"] > 0  # the stand-in's own, measured around it
    assert harness.provenance(rec) == "SB3 2.9.2"


def test_sb3_arms_are_skipped_without_their_interpreter(tmp_exp: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    (tmp_exp / "x.toml").write_text('about = "x"\neval_seeds = [0]\n' + TASK + 'arms = { sb3 = { sb3 = "dqn" } }\n')
    assert harness.run_cmd(run_args("x", tmp_path / "missing" / "python")) == 0
    assert "skipping 1 SB3 runs" in capsys.readouterr().out
    assert not (tmp_path / "runs" / "x").exists()
