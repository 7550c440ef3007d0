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
    "system": "sb3-dqn",
    "algo": "dqn",
    "env": "CartPole-v1",
    "seed": 3,
    "steps": 3000,
    "episodes": 109,
    "updates": 1024,
    "final_return": 163.7,
    "evals": [
        {"step": 1000, "mean": 13.3, "returns": [13.0, 14.0, 13.0]},
        {"step": 2000, "mean": 179.7, "returns": [121.0, 198.0, 220.0]},
        {"step": 3000, "mean": 163.7, "returns": [152.0, 167.0, 172.0]},
    ],
    "inner_wall_s": 20.0,
    "import_s": 2.2,
    "setup_s": 1.7,
    "learn_s": 16.1,
    "eval_s": 0.5,
    "peak_rss_mib": 704.9,
    "torch_num_threads": 2,
    "device": "cpu",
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
#: TASK scored from 0 to 100, so a normalised score is the evaluation mean / 100.
UNIT_TASK = TASK.replace("random = 23.4", "random = 0.0").replace("reference = 500.0", "reference = 100.0")


def write_records(name: str, level: dict[str, float]) -> None:
    """A record for every run experiment `name` schedules: one evaluation, at level[arm] + seed."""
    for task, arm, seed in harness.runs(harness.load(name)):
        path = harness.record_path(name, task, arm, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec = {"evals": [{"step": 1000, "mean": level[arm] + seed}], "wall_s": 2.0, "agent": "agent (commit t123)"}
        path.write_text(json.dumps(rec))


@pytest.fixture
def tmp_exp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """harness.DEFS and harness.RECORDS in tmp_path; write experiment files into the result."""
    (tmp_path / "defs").mkdir()
    monkeypatch.setattr(harness, "DEFS", tmp_path / "defs")
    monkeypatch.setattr(harness, "RECORDS", tmp_path / "runs")
    monkeypatch.setattr(harness, "BOOTSTRAP_REPS", 100)  # seconds, not a minute, on 2 busy cores
    return tmp_path / "defs"


def run_args(name: str, sb3_python: Path) -> argparse.Namespace:
    return argparse.Namespace(name=name, jobs=1, agent=Path("/nonexistent/agent"), sb3_python=sb3_python)


def test_an_sb3_arm_writes_a_record_of_the_agents_shape(tmp_exp: Path, tmp_path: Path) -> None:
    (tmp_exp / "x.toml").write_text(
        'about = "x"\neval_seeds = [3]\n' + TASK + 'arms = { sb3 = { sb3 = "dqn", threads = 1 } }\n'
    )
    canned = tmp_path / "canned.json"
    canned.write_text(json.dumps(CANNED) + "\n")
    python = tmp_path / "python"  # stands in for the SB3 environment's interpreter
    python.write_text(f'#!/bin/sh\necho "$@" > {tmp_path}/argv\necho "torch says hello" >&2\ncat {canned}\n')
    python.chmod(0o755)

    assert harness.run_cmd(run_args("x", python)) == 0

    argv = (tmp_path / "argv").read_text().split()
    assert argv[0] == str(ROOT / "scripts" / "sb3" / "run.py")
    assert argv[1:] == [
        "--algo",
        "dqn",
        "--env",
        "CartPole-v1",
        "--seed",
        "3",
        "--steps",
        "3000",
        "--eval-interval",
        "1000",
        "--eval-episodes",
        "3",
        "--threads",
        "1",
    ]
    rec = json.loads((tmp_path / "runs" / "x" / "cartpole-sb3-seed3.json").read_text())
    agent_rec = json.loads(next((ROOT / "docs" / "results" / "runs" / "overlap").glob("*.json")).read_text())
    # The agent's fields less its own (agent, config), SB3's in their place, and the cost of both kinds.
    assert set(rec) == set(agent_rec) - {"agent", "config"} | {
        "sb3",
        "versions",
        "hyperparameters",
        "outer_wall_s",
        "peak_rss_mib",
        "env_steps_per_s",
    }
    assert (rec["experiment"], rec["task"], rec["arm"], rec["seed"], rec["steps"]) == ("x", "cartpole", "sb3", 3, 3000)
    assert rec["sb3"] == "sb3-dqn" and rec["versions"]["stable_baselines3"] == "2.9.2"
    assert rec["command"] == ["scripts/sb3/run.py", *argv[1:]]
    assert rec["evals"] == [{**e, "success_rate": None} for e in CANNED["evals"]]
    assert rec["hyperparameters"] == CANNED["hyperparameters"]
    assert (
        rec["config_sha256"]
        == hashlib.sha256(json.dumps(CANNED["hyperparameters"], sort_keys=True).encode()).hexdigest()
    )
    assert rec["wall_s"] == 20.0 and rec["env_steps_per_s"] == 150.0
    assert rec["outer_wall_s"] > 0 and rec["peak_rss_mib"] > 0  # the stand-in's own, measured around it
    assert harness.provenance(rec) == "SB3 2.9.2"


def test_sb3_arms_are_skipped_without_their_interpreter(
    tmp_exp: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    (tmp_exp / "x.toml").write_text('about = "x"\neval_seeds = [0]\n' + TASK + 'arms = { sb3 = { sb3 = "dqn" } }\n')
    assert harness.run_cmd(run_args("x", tmp_path / "missing" / "python")) == 0
    assert "skipping 1 SB3 runs" in capsys.readouterr().out
    assert not (tmp_path / "runs" / "x").exists()


def test_an_sb3_arm_may_run_fewer_seeds_than_its_task(tmp_exp: Path) -> None:
    (tmp_exp / "x.toml").write_text(
        'about = "x"\neval_seeds = [0, 1, 2, 3]\n[compare]\nsb3 = "a"\n'
        + UNIT_TASK
        + 'arms = { a = [], sb3 = { sb3 = "dqn", seeds = [0, 1] } }\n'
    )
    exp = harness.load("x")
    assert harness.runs(exp) == [
        ("cartpole", "a", 0),
        ("cartpole", "sb3", 0),
        ("cartpole", "a", 1),
        ("cartpole", "sb3", 1),
        ("cartpole", "a", 2),
        ("cartpole", "a", 3),
    ]
    write_records("x", {"a": 20.0, "sb3": 60.0})
    page = harness.report_lines("x")
    assert any(line.startswith("| a | 4 |") for line in page)
    assert any(line.startswith("| sb3 | 2 |") for line in page)
    assert "- P(sb3 > a), AUC: 1.00 [1.00, 1.00]" in page  # two runs against four
    assert "## Aggregate across tasks" not in page

    (tmp_exp / "x.toml").write_text(
        'about = "x"\neval_seeds = [0]\ntuning_seeds = [100]\n'
        + UNIT_TASK
        + 'arms = { a = [], sb3 = { sb3 = "dqn", seeds = [0, 100] } }\n'
    )
    with pytest.raises(SystemExit, match=r"seeds \[100\] are both tuning and evaluation seeds"):
        harness.load("x")


TUNED = (
    """about = "x"
eval_seeds = [0, 1]
tuning_seeds = [100, 101, 102, 103]
[tuning]
key = "lr"
values = [1e-4, 3e-4, 1e-3]
arms = ["a", "b"]
"""
    + UNIT_TASK
    + """\
arms = { a = ["--algo", "dqn"], b = ["--algo", "bt-dqn"], c = ["--algo", "per-dqn"] }
"""
)
#: Per arm and value, each tuning seed's evaluation means (random 0, reference 100: AUC = mean / 100).
#: a: 1e-4 has the best final return, 1e-3 the best mean AUC (one outlier seed), 3e-4 the best IQM
#: of AUC; b: 1e-4 and 1e-3 tie.
CURVES = {
    ("a", 1e-4): [[0, 0, 60]] * 4,
    ("a", 3e-4): [[30, 30, 30]] * 4,
    ("a", 1e-3): [[0, 0, 0], [0, 0, 0], [10, 10, 10], [200, 200, 200]],
    ("b", 1e-4): [[40, 40, 40]] * 4,
    ("b", 3e-4): [[20, 20, 20]] * 4,
    ("b", 1e-3): [[40, 40, 40]] * 4,
}


def write_tuning_records(exp: dict) -> None:
    for (arm, v), curves in CURVES.items():
        for seed, means in zip(exp["tuning_seeds"], curves, strict=True):
            path = harness.tuning_path("x", exp, "cartpole", arm, v, seed)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(
                json.dumps({"evals": [{"step": 1000 * (i + 1), "mean": m} for i, m in enumerate(means)], "wall_s": 1.0})
            )


def test_the_tuning_rule_takes_the_best_iqm_of_auc_and_the_earlier_value_of_a_tie(tmp_exp: Path) -> None:
    (tmp_exp / "x.toml").write_text(TUNED)
    exp = harness.load("x")
    write_tuning_records(exp)
    assert harness.tuning_path("x", exp, "cartpole", "a", 3e-4, 100).name == "cartpole-a-lr=0.0003-seed100.json"

    best, table = harness.choose(exp, "x", "cartpole", "a")
    assert best == 3e-4
    assert table == {1e-4: (pytest.approx(0.2), 4), 3e-4: (pytest.approx(0.3), 4), 1e-3: (pytest.approx(0.05), 4)}
    assert harness.choose(exp, "x", "cartpole", "b")[0] == 1e-4
    # No choice until every value has every tuning seed.
    harness.tuning_path("x", exp, "cartpole", "b", 3e-4, 103).unlink()
    best, table = harness.choose(exp, "x", "cartpole", "b")
    assert best is None and [n for _, n in table.values()] == [4, 3, 4]


STAND_IN_AGENT = f"""#!{sys.executable}
import json, sys
from pathlib import Path
if sys.argv[1] == "--version":
    print("agent 0.0.0 (commit test123)")
    sys.exit()
args = sys.argv[2:]
run = Path(args[args.index("--run-dir") + 1])
run.mkdir(parents=True)
(run / "config.toml").write_text(repr(args))
lines = [{{"kind": "eval", "step": s, "mean_return": 50.0, "returns": [50.0]}} for s in (1000, 2000, 3000)]
lines.append({{"kind": "timing", "step": 3000, "wall_s": 1.5}})
(run / "metrics.jsonl").write_text("".join(json.dumps(line) + "\\n" for line in lines))
"""


def test_run_evaluates_each_tuned_arm_with_its_chosen_value(
    tmp_exp: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    (tmp_exp / "x.toml").write_text(TUNED)
    exp = harness.load("x")
    write_tuning_records(exp)
    agent = tmp_path / "agent"
    agent.write_text(STAND_IN_AGENT)
    agent.chmod(0o755)

    args = run_args("x", tmp_path / "no-sb3")
    args.agent = agent
    assert harness.run_cmd(args) == 0
    out = capsys.readouterr().out
    assert "tuning lr: 0 of 24 runs to do" in out and "x: 6 of 6 runs to do" in out
    for arm, value in (("a", 3e-4), ("b", 1e-4), ("c", None)):
        rec = json.loads(harness.record_path("x", "cartpole", arm, 1).read_text())
        assert rec.get("tuning") == (None if value is None else {"key": "lr", "value": value})
        tail = rec["command"][-2:]
        assert tail == (["--algo", rec["command"][-1]] if value is None else ["--set", f"lr={value}"])

    page = "\n".join(harness.report_lines("x"))
    assert "| cartpole | a | 0.200 | **0.300** | 0.050 |" in page
    assert "| cartpole | b | **0.400** | 0.200 | 0.400 |" in page
    # An evaluation record that ran another value than the rule's is refused.
    path = harness.record_path("x", "cartpole", "a", 0)
    path.write_text(json.dumps({**json.loads(path.read_text()), "tuning": {"key": "lr", "value": 1e-3}}))
    with pytest.raises(SystemExit, match="ran with lr=0.001, but the tuning records choose 0.0003"):
        harness.report_lines("x")


@pytest.mark.parametrize(
    ("arm", "key", "message"),
    [
        ('["--algo", "dqn", "--set", "lr=0.1"]', "lr", "already sets lr, the tuning key"),
        ('["--lr", "0.1"]', "lr", "already sets lr, the tuning key"),
        ('["--batch-size=32"]', "batch_size", "already sets batch_size, the tuning key"),
        ('{ sb3 = "dqn" }', "lr", "is an SB3 arm"),
        ('["--algo", "dqn"]', "eval_interval", "the harness sets eval_interval itself"),
    ],
)
def test_a_tuning_key_an_arm_sets_is_refused(tmp_exp: Path, arm: str, key: str, message: str) -> None:
    (tmp_exp / "x.toml").write_text(
        f'about = "x"\neval_seeds = [0]\ntuning_seeds = [100]\n'
        f'[tuning]\nkey = "{key}"\nvalues = [1, 2]\narms = ["a"]\n'
        + TASK
        + f'arms = {{ a = {arm}, b = ["--set", "{key}=1"] }}\n'
    )
    with pytest.raises(SystemExit, match=message):
        harness.load("x")


def test_the_aggregate_across_tasks_needs_the_same_seeds_everywhere(tmp_exp: Path) -> None:
    (tmp_exp / "x.toml").write_text(
        'about = "x"\neval_seeds = [0, 1]\n[compare]\nb = "a"\n'
        + UNIT_TASK
        + "arms = { a = [], b = [] }\n"
        + UNIT_TASK.replace("cartpole", "other")
        + "arms = { a = [], b = [] }\n"
    )
    write_records("x", {"a": 20.0, "b": 60.0})

    page = harness.report_lines("x")
    assert "| b | 0.605 [0.600, 0.610] | 0.605 [0.600, 0.610] | 0.605 [0.600, 0.610] | 0.605 [0.600, 0.610] |" in page
    assert "- P(b > a) across tasks, AUC: 1.00 [1.00, 1.00]" in page
    assert "![Performance profiles of the normalised final return](x/profile.png)" in page
    assert any(line.startswith("**Cost**: 8 runs (0 of them tuning), 16 s of wall time in all") for line in page)

    harness.record_path("x", "other", "a", 1).unlink()
    page = harness.report_lines("x")
    assert "## Aggregate across tasks" not in page
    assert any("over tasks cartpole, other, seeds 0 (what every arm has)" in line for line in page)
    # An arm with no records on a task (an SB3 arm skipped) leaves the profile to the others.
    for seed in (0, 1):
        harness.record_path("x", "other", "b", seed).unlink()
    assert harness.shared(harness.load("x"), "x") == (["a"], ["cartpole", "other"], [0], False)


def test_the_headline_compares_bt_with_its_base_and_waits_for_missing_tasks(
    tmp_exp: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_exp / "e.toml").write_text('about = "e"\neval_seeds = [0, 1]\n' + UNIT_TASK + "arms = { dqn = [], bt = [] }\n")
    write_records("e", {"dqn": 20.0, "bt": 40.0})
    spec = tmp_path / "headline.toml"
    spec.write_text(
        "[paper]\ndiscrete = 0.28\ncontinuous = 0.78\n"
        '[[tasks]]\nlabel = "CartPole-v1"\nfamily = "discrete"\nexperiment = "e"\ntask = "cartpole"\n'
        'base = "dqn"\nbt = "bt"\n'
        '[[tasks]]\nlabel = "LunarLander-v3"\nfamily = "discrete"\nexperiment = "nothing-yet"\n'
        'task = "lunarlander"\nbase = "dqn"\nbt = "bt"\n'
        '[[tasks]]\nlabel = "Acrobot-v1"\nfamily = "discrete"\nexperiment = "no-records"\n'
        'task = "cartpole"\nbase = "dqn"\nbt = "bt"\n'
    )
    no_records = 'about = "n"\neval_seeds = [0, 1]\n' + UNIT_TASK + "arms = { dqn = [], bt = [] }\n"
    (tmp_exp / "no-records.toml").write_text(no_records)
    monkeypatch.setattr(harness, "HEADLINE", spec)
    results = tmp_path / "RESULTS.md"
    results.write_text(
        "# Results\n\n<!-- headline:begin -->\nstale\n<!-- headline:end -->\n\n"
        "<!-- experiments:begin -->\nan old index\n<!-- experiments:end -->\n\nThe rest.\n"
    )

    assert harness.headline_cmd(argparse.Namespace(file=results)) == 0
    text = results.read_text()
    assert text.startswith("# Results\n\n<!-- headline:begin -->\n## Headline") and "stale" not in text
    assert "<!-- headline:end -->\n\n<!-- experiments:begin -->\n## Experiments" in text and "an old index" not in text
    assert text.endswith("<!-- experiments:end -->\n\nThe rest.\n")
    # The index: every experiment file, its runs with records (2 arms x 2 seeds) and their wall time.
    assert "| e | e | 4 of 4 | none | 0.0 h | t123 |" in text.splitlines()
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # IQM of AUC: dqn 0.205, bt 0.405 (two seeds: the plain mean); (0.405 - 0.205) / 0.205 = +98%.
    assert rows["CartPole-v1"].startswith(
        "| CartPole-v1 | dqn | bt | 0.205 [0.200, 0.210] | 0.405 [0.400, 0.410] | +98% ["
    )
    assert rows["CartPole-v1"].endswith("| 1.00 [1.00, 1.00] | 0, 1 | t123 | |")
    assert rows["LunarLander-v3"] == "| LunarLander-v3 | dqn | bt | not run yet | | | | | | |"
    assert rows["Acrobot-v1"] == "| Acrobot-v1 | dqn | bt | 0 of 2 seeds so far | | | | | | |"
    assert rows["**discrete: 1 of 3 tasks**"].endswith("| 0, 1 | t123 | +28% |")
    assert rows["**continuous: 0 of 0 tasks**"].endswith("| not run yet | | | | | | +78% |")
    assert "Our BT formula is a reconstruction ([BACKTRACK.md](BACKTRACK.md))" in text
    # The reading: the family's verdict from its interval, then the paper's figure against it.
    (discrete,) = [line for line in text.splitlines() if line.startswith("- **discrete**")]
    assert discrete.startswith(
        "- **discrete**, 1 of 3 tasks (LunarLander-v3, Acrobot-v1: not in yet): BT above its base, +98% ["
    )
    assert (
        "the paper's +28% lies outside the interval: not reproduced on these tasks. Per task: CartPole-v1: BT above"
        in discrete
    )
    assert "- **continuous**, 0 of 0 tasks: nothing to read yet." in text

    # One more evaluation seed planned: the task waits for it, and leaves the aggregate.
    (tmp_exp / "e.toml").write_text(
        'about = "e"\neval_seeds = [0, 1, 2]\n' + UNIT_TASK + "arms = { dqn = [], bt = [] }\n"
    )
    assert harness.headline_cmd(argparse.Namespace(file=results)) == 0
    rows = {
        line.split(" | ")[0].lstrip("| "): line for line in results.read_text().splitlines() if line.startswith("| ")
    }
    assert rows["CartPole-v1"] == "| CartPole-v1 | dqn | bt | 2 of 3 seeds so far | | | | | | |"
    assert rows["**discrete: 0 of 3 tasks**"].endswith("| not run yet | | | | | | +28% |")


def test_the_reading_claims_no_more_than_the_interval() -> None:
    assert harness.verdict((-0.14, -0.28, -0.07)) == "BT below its base, -14% [-28%, -7%]"
    assert harness.verdict((0.3, 0.1, 0.5)) == "BT above its base, +30% [+10%, +50%]"
    assert harness.verdict((-0.08, -0.37, 0.2)) == "no difference shown, -8% [-37%, +20%] (the interval holds 0)"
    assert harness.against_paper((-0.14, -0.28, -0.07), 0.28).endswith(
        "outside the interval: not reproduced on these tasks"
    )
    assert harness.against_paper((0.3, 0.1, 0.5), 0.28).endswith("which excludes 0: consistent with it on these tasks")
    assert harness.against_paper((0.1, -0.2, 0.9), 0.78).endswith("but so does 0: neither reproduced nor ruled out")


def test_what_an_arm_sets() -> None:
    assert harness.sets(["--algo", "dqn", "--set", "lr=0.1"], "lr")
    assert harness.sets(["--batch-size", "32"], "batch_size") and harness.sets(["--batch-size=32"], "batch_size")
    assert not harness.sets([], "lr")
    assert not harness.sets(["--set", "lr_decay=1", "--lrx", "1"], "lr")


def test_a_q_error_task_scores_the_error_curve_lower_is_better(tmp_exp: Path) -> None:
    (tmp_exp / "q.toml").write_text(
        'about = "q"\neval_seeds = [0, 1]\n[tasks.gw]\nenv = "RobotGridWorld-v0"\nsteps = 3000\n'
        'eval_interval = 3000\neval_episodes = 1\nmetric = "q_error"\nrandom = 0.4\nreference = 0.0\n'
        'arms = { a = ["--algo", "dqn"] }\n'
    )
    exp = harness.load("q")
    for seed, errors in ((0, (0.4, 0.2, 0.1)), (1, (0.4, 0.3, 0.2))):
        path = harness.record_path("q", "gw", "a", seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        q = [{"step": 1000 * (i + 1), "by_action": {"up": e - 0.05, "down": e + 0.05}} for i, e in enumerate(errors)]
        # The evaluation returns say otherwise; the task's metric is the error.
        path.write_text(json.dumps({"evals": [{"step": 3000, "mean": 1.0}], "q_error": q}))
    final, auc, seeds = harness.scores(exp, "q", "gw", "a")
    assert seeds == [0, 1]
    assert final == pytest.approx([1 - 0.1 / 0.4, 1 - 0.2 / 0.4])
    assert auc == pytest.approx([1 - (0.7 / 3) / 0.4, 1 - 0.3 / 0.4])


def test_a_tuning_flag_replaces_set(tmp_exp: Path) -> None:
    exp = {"tuning": {"key": "lr", "values": [1e-4]}}
    assert harness.tuning_flags(exp, 1e-4) == ["--set", "lr=0.0001"]
    exp["tuning"]["flag"] = "--lr"
    assert harness.tuning_flags(exp, 1e-4) == ["--lr", "0.0001"]
