"""The Rust server (protocol/src/bin/env-server-rs.rs) through the Python client: RemoteEnv passes
gymnasium's checker against it, and its envs declare what the Python server's do."""

from __future__ import annotations

import pytest
from gymnasium.utils.env_checker import check_env

from env_server import spaces
from env_server.client import RemoteEnv, Session
from conftest import RUST_SERVER, RUST_SERVER_BIN, Server

ENV_IDS = ["CartPole-v1", "MountainCar-v0", "Pendulum-v1", "RobotGridWorld-v0"]


@pytest.fixture(scope="module")
def rust_url():
    if not RUST_SERVER_BIN.exists():
        pytest.fail(f"no {RUST_SERVER_BIN}: cargo build --release -p protocol --features server "
                    "--bin env-server-rs (make test does), or set ENV_SERVER_RS")
    server = Server(command=RUST_SERVER)
    yield server.url
    server.stop()


@pytest.fixture(scope="module")
def python_url():
    server = Server(*[a for env_id in ENV_IDS for a in ("--allow", env_id)])
    yield server.url
    server.stop()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env(rust_url, env_id):
    renders = env_id == "RobotGridWorld-v0"  # the one native env with a frame
    env = RemoteEnv(env_id, url=rust_url, seed=0, render_mode="rgb_array" if renders else None)
    try:
        check_env(env, skip_render_check=not renders)
    finally:
        env.close()


def _spec(url: str, env_id: str) -> dict:
    session = Session(url)
    try:
        return session.request("GET", f"/v1/envs/{env_id}")
    finally:
        session.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_limits_and_kwargs_are_the_python_servers(rust_url, python_url, env_id):
    rust, python = _spec(rust_url, env_id), _spec(python_url, env_id)
    for key in ("observation_space", "action_space"):  # float32 bounds are written differently
        assert spaces.from_json(rust[key]) == spaces.from_json(python[key]), key
    for key in ("max_episode_steps", "reward_range", "kwargs", "has_q_star"):
        assert rust[key] == python[key], key
    assert rust["source"] == "rust"
