"""The Rust server (env-server-rs/src/main.rs) through the Python client: RemoteEnv passes
gymnasium's checker against it, and its envs declare and play what the Python server's do."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUST_SERVER, RUST_SERVER_BIN, Server
from env_server import spaces
from env_server.client import RemoteEnv, RemoteVectorEnv, Session
from gymnasium.utils.env_checker import check_env

ENV_IDS = ["CartPole-v1", "MountainCar-v0", "Pendulum-v1", "RobotGridWorld-v0"]


@pytest.fixture(scope="module")
def rust_url():
    if not RUST_SERVER_BIN.exists():
        pytest.fail(
            f"no {RUST_SERVER_BIN}: cargo build --release -p env-server-rs (make test does), or set ENV_SERVER_RS"
        )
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
# env-server-rs/src/rng.rs), so only speed tells them apart.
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


def _render(url: str, seed: int, actions) -> list:
    env = RemoteEnv("RobotGridWorld-v0", url=url, kwargs={"slip": 0.0}, render_mode="rgb_array")
    try:
        env.reset(seed=seed)
        frames = [env.render()]
        for a in actions:
            env.step(a)
            frames.append(env.render())
        return frames
    finally:
        env.close()


def test_grid_world_frames_are_the_python_servers(rust_url, python_url):
    # The pixel observations below resize these frames: they must start out the same.
    actions = [1, 1, 2, 3, 0]
    for r, p in zip(_render(rust_url, 5, actions), _render(python_url, 5, actions), strict=True):
        assert r.dtype == p.dtype == np.uint8
        np.testing.assert_array_equal(r, p)


# Observation configs of the grid world (160 x 160 frames by default): shrinking by a
# fraction and by whole factors, growing (bilinear in OpenCV's INTER_AREA), gray, state
# beside pixels, stacks, and vector copies.
PIXEL_CONFIGS = [
    ("pixels-84", {"mode": "pixels"}, None),
    ("pixels-40x30-gray", {"mode": "pixels", "width": 40, "height": 30, "grayscale": True}, None),
    ("pixels-upscaled", {"mode": "pixels", "width": 180, "height": 176}, None),
    ("pixels-wider-lower", {"mode": "pixels", "width": 200, "height": 120}, None),
    ("both", {"mode": "both", "width": 64, "height": 48}, None),
    ("pixels-stack-4", {"mode": "pixels", "width": 32, "height": 32, "frame_stack": 4}, None),
    ("state-stack-3", {"frame_stack": 3}, None),
    ("vector-3-pixels", {"mode": "pixels", "width": 42, "height": 42}, 3),
    ("vector-2-both-stack-2", {"mode": "both", "width": 20, "height": 20, "grayscale": True, "frame_stack": 2}, 2),
]
# The shortest way to the default goal (Q*'s greedy actions), then some steps of the next episode.
GRID_ACTIONS = [1] * 7 + [3] * 4 + [0] * 5 + [3] * 3 + [1] * 7 + [3] * 2 + [1, 3, 2, 0, 1] * 2


def _observed_episode(url: str, observation: dict, num_envs: int | None, seed: int):
    kwargs = {"slip": 0.0}
    if num_envs is None:
        env = RemoteEnv("RobotGridWorld-v0", url=url, kwargs=kwargs, observation=observation)
    else:
        env = RemoteVectorEnv("RobotGridWorld-v0", num_envs, url=url, kwargs=kwargs, observation=observation)
    try:
        space = spaces.from_json(env.instance["observation_space"])
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in GRID_ACTIONS:
            obs, reward, terminated, truncated, _ = env.step(a if num_envs is None else [a] * num_envs)
            out.append((obs, reward, terminated, truncated))
            if num_envs is None and (terminated or truncated):
                out.append(env.reset()[0])
        return space, out
    finally:
        env.close()


def _assert_observations_close(r, p):
    if isinstance(p, dict):
        assert list(r) == list(p)
        for key in p:
            _assert_observations_close(r[key], p[key])
        return
    r, p = np.asarray(r), np.asarray(p)
    assert r.dtype == p.dtype and r.shape == p.shape
    if p.dtype == np.uint8:  # resized by hand in Rust, by OpenCV in Python
        assert np.abs(r.astype(int) - p.astype(int)).max(initial=0) <= 1
    else:
        np.testing.assert_allclose(r, p, rtol=1e-6)


@pytest.mark.parametrize("observation, num_envs", [c[1:] for c in PIXEL_CONFIGS], ids=[c[0] for c in PIXEL_CONFIGS])
def test_observation_configs_are_the_python_servers(rust_url, python_url, observation, num_envs):
    rust_space, rust = _observed_episode(rust_url, observation, num_envs, seed=3)
    python_space, python = _observed_episode(python_url, observation, num_envs, seed=3)
    assert rust_space == python_space
    assert len(rust) == len(python)
    ended = False
    for r, p in zip(rust, python):
        if isinstance(p, tuple):
            _assert_observations_close(r[0], p[0])
            np.testing.assert_array_equal(r[1], p[1])
            np.testing.assert_array_equal(r[2], p[2])
            np.testing.assert_array_equal(r[3], p[3])
            ended = ended or np.any(p[2]) or np.any(p[3])
        else:
            _assert_observations_close(r, p)
    assert ended, "the actions should reach the goal at least once"
