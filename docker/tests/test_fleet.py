"""The fleet in real containers (`make test-docker`, which builds the images
first): compose with two env-server replicas and a token, BT DQN training
across both while one is killed and started again, the eval service's
report, and the images' security defaults.

Images and compose come from the environment docker/test.sh sets
(ENV_SERVER_IMAGE, AGENT_IMAGE, COMPOSE)."""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = ROOT / "docker" / "compose.yaml"
COMPOSE = os.environ.get("COMPOSE", "docker-compose").split()
ENV_SERVER_IMAGE = os.environ.get("ENV_SERVER_IMAGE", "env-server:test")
AGENT_IMAGE = os.environ.get("AGENT_IMAGE", "bt-agent:test")
RUN = "fleet-cartpole"
STEPS = 20_000
ACTORS = 2
# BT DQN's tuned CartPole-v1 defaults at 20,000 steps (of the 50,000 they
# are for), two actors: a learned policy, not a converged one. A random
# policy scores about 22; uninterrupted runs of seeds 0-2 on the host end
# their last evaluation at 124, 216 and 169 (docs/DEPLOY.md).
FINAL_BOUND = 100.0


def docker(*args: str, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess:
    done = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)
    if check and done.returncode != 0:
        raise AssertionError(f"docker {' '.join(args)}: {done.returncode}\n{done.stderr}")
    return done


class Fleet:
    """One compose project: its own network, volume and containers."""

    def __init__(self, token_file: Path, token: str):
        self.project = f"btfleet{os.getpid()}"
        self.token = token
        self.env = {
            **os.environ,
            "ENV_TOKEN_FILE": str(token_file),
            "RUN": RUN,
            "STEPS": str(STEPS),
            "ACTORS": str(ACTORS),
            "SEED": "0",
            # Two actors: a training round every 128 vector steps keeps the
            # tuned defaults' updates per transition (256 steps of one actor).
            "TRAIN_FLAGS": "--set train_freq=128",
        }

    def compose(
        self, *args: str, env: dict[str, str] | None = None, check: bool = True, timeout: float = 900
    ) -> subprocess.CompletedProcess:
        done = subprocess.run(
            [*COMPOSE, "-p", self.project, "-f", str(COMPOSE_FILE), *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**self.env, **(env or {})},
        )
        if check and done.returncode != 0:
            raise AssertionError(f"compose {' '.join(args)}: {done.returncode}\n{done.stdout}\n{done.stderr}")
        return done

    def containers(self, service: str) -> list[str]:
        ids = docker(
            "ps",
            "-a",
            "-q",
            "--filter",
            f"label=com.docker.compose.project={self.project}",
            "--filter",
            f"label=com.docker.compose.service={service}",
        ).stdout.split()

        # By replica number, so "the second replica" is always the same one.
        def number(c):
            return int(
                docker("inspect", "-f", '{{index .Config.Labels "com.docker.compose.container-number"}}', c).stdout
            )

        return sorted(ids, key=number)

    def wait_healthy(self, replicas: int, timeout: float = 180) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            states = [
                docker("inspect", "-f", "{{.State.Health.Status}}", c).stdout.strip()
                for c in self.containers("env-server")
            ]
            if states.count("healthy") == replicas:
                return
            time.sleep(2)
        raise AssertionError(f"env-server replicas not healthy within {timeout} s: {states}")

    @property
    def network(self) -> str:
        return f"{self.project}_default"

    def read_run_file(self, path: str) -> str:
        """A file of the runs volume, read by a throwaway agent container."""
        return docker(
            "run", "--rm", "-v", f"{self.project}_runs:/runs", "--entrypoint", "cat", AGENT_IMAGE, f"/runs/{path}"
        ).stdout


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    token = secrets.token_hex(16)
    token_file = tmp_path_factory.mktemp("secret") / "env_token"
    token_file.write_text(token + "\n")
    token_file.chmod(0o644)  # read by the containers' own (non-root) user
    fleet = Fleet(token_file, token)
    fleet.compose("up", "-d", "--scale", "env-server=2", "env-server")
    try:
        fleet.wait_healthy(2)
        yield fleet
    finally:
        for c in fleet.containers("env-server") + fleet.containers("train"):
            print(f"--- logs of {c} (tail)\n{docker('logs', '--tail', '30', c, check=False).stderr}")
        fleet.compose("down", "-v", "--remove-orphans", check=False)


def _metrics(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def trained(fleet):
    """Training across both replicas; the second is killed mid-run and started again."""
    fleet.compose("up", "-d", "--scale", "env-server=2", "train")
    (train,) = fleet.containers("train")
    deadline = time.monotonic() + 900
    step = 0
    while step < STEPS * 0.4:
        assert time.monotonic() < deadline, "training made no headway"
        tail = docker("exec", train, "tail", "-n", "1", f"/runs/{RUN}/metrics.jsonl", check=False)
        if tail.returncode == 0 and tail.stdout.strip():
            step = json.loads(tail.stdout)["step"]
        elif docker("inspect", "-f", "{{.State.Running}}", train).stdout.strip() != "true":
            raise AssertionError(f"training stopped early:\n{docker('logs', train).stderr}")
        time.sleep(1)
    victim = fleet.containers("env-server")[1]
    docker("kill", victim)
    time.sleep(5)
    docker("start", victim)
    code = int(docker("wait", train, timeout=1200).stdout)
    logs = docker("logs", train).stderr
    return code, logs, _metrics(fleet.read_run_file(f"{RUN}/metrics.jsonl")), step


def test_training_completes_through_a_lost_replica(trained):
    code, logs, metrics, killed_at = trained
    assert code == 0, logs
    assert metrics[-1]["step"] >= STEPS
    events = [r for r in metrics if r["kind"] == "server"]
    assert any(e["event"] == "lost" and e["step"] >= killed_at for e in events), events
    assert "lost" in logs


def test_no_episode_of_the_lost_replica_ends_as_terminated_by_the_loss(trained):
    _, _, metrics, _ = trained
    episodes = [r for r in metrics if r["kind"] == "episode"]
    lost = [r for r in metrics if r["kind"] == "server" and r["event"] == "lost" and r["role"] == "actors"]
    assert lost, [r for r in metrics if r["kind"] == "server"]
    for event in lost:
        for actor in event["actors"]:
            mine = [r for r in episodes if r["actor"] == actor]
            # Steps count every actor's stored transitions: the cut episode's
            # record comes after the other actors' transitions of that step.
            cut = [r for r in mine if r.get("interrupted") and event["step"] <= r["step"] <= event["step"] + ACTORS]
            # An actor whose episode had just ended (its next-step autoreset was
            # due or done: the last two env steps) had none under way.
            before = [r for r in mine if r["step"] <= event["step"]]
            just_ended = bool(before) and before[-1]["step"] >= event["step"] - 2 * ACTORS
            assert cut or just_ended, (event, mine[-3:])
            assert all(r["truncated"] and not r["terminated"] for r in cut), cut


def test_the_final_evaluation_reaches_the_bound(trained):
    _, _, metrics, _ = trained
    evals = [r for r in metrics if r["kind"] == "eval"]
    assert evals and evals[-1]["step"] >= STEPS
    assert evals[-1]["mean_return"] >= FINAL_BOUND, evals[-1]


def test_the_eval_service_leaves_a_report_spread_over_the_replicas(fleet, trained):
    fleet.compose("run", "--rm", "eval", env={"EPISODES": "20"})
    summary = json.loads(fleet.read_run_file(f"{RUN}/eval/summary.json"))
    episodes = _metrics(fleet.read_run_file(f"{RUN}/eval/episodes.jsonl"))
    table = fleet.read_run_file(f"{RUN}/eval/summary.md")
    assert sorted(e["seed"] for e in episodes) == list(range(20)), "seeds 0..19, once each"
    assert len({e["server"] for e in episodes}) == 2, "episodes spread over both replicas"
    (result,) = summary["results"]
    returns = [e["return"] for e in episodes]
    assert result["episodes"] == 20 and result["mean"] == pytest.approx(sum(returns) / 20)
    assert result["min"] <= result["iqm"] <= result["max"]
    assert result["ci95"][0] <= result["mean"] <= result["ci95"][1]
    assert "| IQM |" in table and "95% CI of the mean" in table


def test_the_eval_service_fails_below_min_return(fleet, trained):
    done = fleet.compose("run", "--rm", "eval", env={"EPISODES": "4", "EVAL_FLAGS": "--min-return 1e9"}, check=False)
    assert done.returncode == 3, done.stdout + done.stderr
    assert json.loads(fleet.read_run_file(f"{RUN}/eval/summary.json"))["passed"] is False


def test_the_containers_run_as_a_non_root_user(fleet):
    for image in (ENV_SERVER_IMAGE, AGENT_IMAGE):
        user = docker("image", "inspect", "-f", "{{.Config.User}}", image).stdout.strip()
        assert user and user.split(":")[0] not in ("0", "root"), (image, user)
    for c in fleet.containers("env-server"):
        assert docker("exec", c, "id", "-u").stdout.strip() != "0"


CLIENT = """
import sys, urllib.request, urllib.error
def status(headers):
    req = urllib.request.Request("http://env-server:8000/v1/info", headers=headers)
    try:
        return urllib.request.urlopen(req, timeout=10).status
    except urllib.error.HTTPError as e:
        return e.code
print(status({}), status({"Authorization": "Bearer " + sys.argv[1]}))
"""


def test_a_replica_refuses_an_unauthenticated_request_from_another_container(fleet):
    out = docker(
        "run",
        "--rm",
        "--network",
        fleet.network,
        "--entrypoint",
        "python3",
        ENV_SERVER_IMAGE,
        "-c",
        CLIENT,
        fleet.token,
    ).stdout.split()
    assert out == ["401", "200"]


def test_the_image_without_a_token_refuses_to_listen_beyond_loopback():
    done = docker("run", "--rm", ENV_SERVER_IMAGE, check=False, timeout=120)
    assert done.returncode != 0
    assert "refusing to listen on 0.0.0.0:8000" in done.stderr, done.stderr


def test_the_image_serves_mujoco_pixels_on_a_read_only_root():
    """As the Kubernetes manifest runs it: read-only root, a tmpfs /tmp."""
    c = docker(
        "run", "-d", "--read-only", "--tmpfs", "/tmp", "-e", "ENV_SERVER_TOKEN=t", ENV_SERVER_IMAGE
    ).stdout.strip()
    try:
        deadline = time.monotonic() + 120
        while docker("inspect", "-f", "{{.State.Health.Status}}", c).stdout.strip() != "healthy":
            assert time.monotonic() < deadline, docker("logs", c).stderr
            time.sleep(2)
        probe = (
            "import json, urllib.request as u\n"
            "def call(m, p, b=None):\n"
            "    r = u.Request('http://127.0.0.1:8000' + p, method=m, data=b and json.dumps(b).encode(),\n"
            "                  headers={'Authorization': 'Bearer t', 'Content-Type': 'application/json'})\n"
            "    return json.loads(u.urlopen(r, timeout=120).read())\n"
            "i = call('POST', '/v1/instances', {'env_id': 'dm_control/reacher/easy'})['instance_id']\n"
            "call('POST', f'/v1/instances/{i}/reset', {'seed': 0})\n"
            "print(call('GET', f'/v1/instances/{i}/render')['frame']['shape'])\n"
        )
        assert docker("exec", c, "python3", "-c", probe).stdout.strip() == "[240, 320, 3]"
    finally:
        docker("rm", "-f", c, check=False)
