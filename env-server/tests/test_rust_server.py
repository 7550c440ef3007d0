"""The Rust server (protocol/src/bin/env-server-rs.rs) through the Python client: RemoteEnv passes
gymnasium's checker against it, and its envs declare and play what the Python server's do."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from env_server import spaces
from env_server.client import RemoteEnv, RemoteVectorEnv, Session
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
    if rust["supports_pixels"]:  # the grid world, the one native env that renders
        assert rust["render_fps"] == python["render_fps"] is not None
    assert rust["source"] == "rust"


# Same seed, same episode: both servers' envs draw from numpy's generator (the Rust one's
# protocol/src/server/rng.rs), so only speed tells them apart.
EPISODES = [
    ("CartPole-v1", None, [0, 1, 1, 0, 1, 0, 0, 1] * 25),
    ("MountainCar-v0", None, [2, 0, 1, 2] * 30),
    ("Pendulum-v1", None, [[-2.0], [0.5], [1.5], [-0.7]] * 30),
    # A random start and slips: uniform draws and bounded integers.
    ("RobotGridWorld-v0", {"start": [], "slip": 0.4}, [1, 3, 0, 2, 3, 1] * 30),
]


def _episode(url: str, env_id: str, kwargs, actions, seed: int) -> list:
    env = RemoteEnv(env_id, url=url, kwargs=kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(a)
            out.append((obs, reward, terminated, truncated))
            if terminated or truncated:
                out.append(env.reset()[0])  # unseeded: the seeded stream goes on
        return out
    finally:
        env.close()


@pytest.mark.parametrize("env_id, kwargs, actions", EPISODES, ids=[e[0] for e in EPISODES])
@pytest.mark.parametrize("seed", [0, 7, 2**40 + 3])
def test_a_seed_gives_the_python_servers_episode(rust_url, python_url, env_id, kwargs, actions, seed):
    rust = _episode(rust_url, env_id, kwargs, actions, seed)
    python = _episode(python_url, env_id, kwargs, actions, seed)
    assert len(rust) == len(python)
    for r, p in zip(rust, python):
        if isinstance(r, tuple):
            np.testing.assert_allclose(r[0], p[0], rtol=1e-5, atol=1e-6)
            assert r[1] == pytest.approx(p[1], rel=1e-6, abs=1e-9) and r[2:] == p[2:]
        else:  # a reset's observation: the same draws, exactly
            np.testing.assert_array_equal(r, p)


def test_vector_copies_are_seeded_as_the_python_servers(rust_url, python_url):
    starts = []
    for url in (rust_url, python_url):
        env = RemoteVectorEnv("CartPole-v1", 4, url=url)
        try:
            starts.append(env.reset(seed=11)[0])
        finally:
            env.close()
    np.testing.assert_array_equal(*starts)
