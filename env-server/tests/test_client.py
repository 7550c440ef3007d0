"""env_server.client against a real server subprocess: gymnasium's checker, local-vs-remote determinism,
RemoteVectorEnv vs gymnasium's SyncVectorEnv, error mapping, closing."""

from __future__ import annotations

import gc
import warnings

import env_server.tasks  # noqa: F401  (registers RobotGridWorld-v0 for the local side)
import gymnasium
import numpy as np
import plugin_envs  # noqa: F401  (conftest puts tests/plugins on the path; registers test/Spaces-v0 locally)
import pytest
from conftest import Server
from env_server import errors
from env_server.client import RemoteEnv, RemoteError, RemoteVectorEnv, Session
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv


@pytest.fixture(scope="module")
def url():
    server = Server("--allow", "test/Spaces-v0")
    yield server.url
    server.stop()


def open_instances(url: str) -> set[str]:
    session = Session(url)
    try:
        return {i["instance_id"] for i in session.request("GET", "/v1/instances")["instances"]}
    finally:
        session.close()


def assert_same(a, b) -> None:
    """Exact equality of (nested) gymnasium values: arrays by dtype, shape and bits; bools as bools.

    JSON has one kind of array, so a list and a tuple compare equal, and numbers compare by value.
    """
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (a, b)
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert isinstance(b, (tuple, list)) and len(a) == len(b), (a, b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, (a, b)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (a, b)
    else:
        a = a.item() if isinstance(a, np.generic) else a
        b = b.item() if isinstance(b, np.generic) else b
        assert isinstance(a, bool) == isinstance(b, bool) and a == b, (a, b)


# ------------------------------------------------------------ gymnasium's checker


@pytest.mark.parametrize("env_id", ["CartPole-v1", "LunarLander-v3", "dm_control/reacher/easy", "RobotGridWorld-v0"])
def test_check_env(url, env_id):
    env = RemoteEnv(env_id, url=url, seed=0, render_mode="rgb_array")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        # the server's render_fps is the client's metadata, as a gymnasium.Env declares it
        assert not [w for w in caught if "render fps" in str(w.message)], caught
        assert env.metadata["render_fps"] == env.instance["render_fps"] > 0
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    finally:
        env.close()
    assert env.instance_id not in open_instances(url)


def test_render_fps_is_the_local_envs(url):
    for env_id in ("CartPole-v1", "RobotGridWorld-v0"):
        env = RemoteEnv(env_id, url=url)
        envs = RemoteVectorEnv(env_id, num_envs=2, url=url)
        try:
            want = gymnasium.make(env_id).metadata["render_fps"]
            assert env.metadata["render_fps"] == envs.metadata["render_fps"] == want
        finally:
            env.close()
            envs.close()
    env = RemoteEnv("test/Spaces-v0", url=url)  # cannot render: no fps to declare
    try:
        assert env.instance["render_fps"] is None and "render_fps" not in env.metadata
    finally:
        env.close()


def test_check_env_on_every_space_kind(url):
    env = RemoteEnv("test/Spaces-v0", url=url, seed=0)
    try:
        assert env.observation_space == gymnasium.make("test/Spaces-v0").observation_space
        assert list(env.observation_space.spaces) == ["z_discrete", "box", "multi_discrete", "multi_binary", "tuple"]
        check_env(env, skip_render_check=True)
    finally:
        env.close()


# ------------------------------------------------------------ local vs remote


def run_episodes(env, seeds, actions_rng, episodes: int, render: bool = False):
    """Transitions of `episodes` episodes; the first reset of each is seeded from seeds."""
    trace = []
    for episode in range(episodes):
        obs, info = env.reset(seed=seeds[episode])
        trace.append(("reset", obs, info, env.render() if render else None))
        while True:
            action = int(actions_rng.integers(2))
            obs, reward, terminated, truncated, info = env.step(action)
            trace.append(("step", obs, reward, terminated, truncated, info))
            if terminated or truncated:
                break
    return trace


def test_cartpole_local_and_remote_trajectories_are_identical(url):
    remote = RemoteEnv("CartPole-v1", url=url, render_mode="rgb_array")
    local = gymnasium.make("CartPole-v1", render_mode="rgb_array")
    try:
        seeds = [123, None, None, 7]  # unseeded resets continue the seeded generator
        got = run_episodes(remote, seeds, np.random.default_rng(0), 4, render=True)
        want = run_episodes(local, seeds, np.random.default_rng(0), 4, render=True)
        assert len(got) == len(want) > 8
        for g, w in zip(got, want):
            assert g[0] == w[0]
            assert_same(list(g[1:]), list(w[1:]))
    finally:
        remote.close()
        local.close()


def test_creation_seed_is_used_by_the_first_unseeded_reset(url):
    remote = RemoteEnv("CartPole-v1", url=url, seed=5)
    local = gymnasium.make("CartPole-v1")
    try:
        obs, _ = remote.reset()
        want, _ = local.reset(seed=5)
        assert_same(obs, want)
        # the action space is seeded too, as the server seeds its own
        space = gymnasium.spaces.Discrete(2)
        space.seed(5)
        assert [remote.action_space.sample() for _ in range(20)] == [space.sample() for _ in range(20)]
    finally:
        remote.close()


def test_grid_world_local_and_remote_agree_with_q_star(url):
    kwargs = {"rows": 5, "cols": 6, "walls": [[1, 2], [2, 2], [3, 2]], "goal": [4, 5], "slip": 0.1}
    remote = RemoteEnv("RobotGridWorld-v0", url=url, kwargs=kwargs)
    local = gymnasium.make("RobotGridWorld-v0", **kwargs)
    try:
        rng_r, rng_l = np.random.default_rng(3), np.random.default_rng(3)
        obs_r, info_r = remote.reset(seed=11)
        obs_l, info_l = local.reset(seed=11)
        assert_same((obs_r, info_r), (obs_l, info_l))
        for _ in range(60):
            step_r = remote.step(int(rng_r.integers(4)))
            step_l = local.step(int(rng_l.integers(4)))
            assert_same(step_r, step_l)
            if step_r[2] or step_r[3]:
                break
        q_remote = remote.q_star(0.9)
        q_local = local.get_wrapper_attr("q_star")(0.9)
        assert q_remote["gamma"] == 0.9
        assert q_remote["actions"] == list(q_local["actions"])
        for key, dtype in (("observations", np.float32), ("q", np.float64), ("cells", np.int64)):
            assert q_remote[key].dtype == dtype
            np.testing.assert_array_equal(q_remote[key], np.asarray(q_local[key], dtype))
        np.testing.assert_array_equal(q_remote["terminal"], np.asarray(q_local["terminal"], bool))
        assert q_remote["q"].shape == (len(q_remote["cells"]), 4)
    finally:
        remote.close()
        local.close()


# ------------------------------------------------------------------ vector env


def test_vector_cartpole_matches_sync_vector_env(url):
    n = 4
    remote = RemoteVectorEnv("CartPole-v1", num_envs=n, url=url)
    local = SyncVectorEnv([lambda: gymnasium.make("CartPole-v1")] * n, autoreset_mode=AutoresetMode.NEXT_STEP)
    try:
        assert remote.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert remote.num_envs == n
        assert remote.single_observation_space == local.single_observation_space
        assert remote.single_action_space == local.single_action_space
        assert remote.observation_space == local.observation_space
        assert remote.action_space == local.action_space
        assert remote.instance["vectorization"] == "sync"

        obs_r, info_r = remote.reset(seed=42)
        obs_l, info_l = local.reset(seed=42)
        assert_same((obs_r, info_r), (obs_l, info_l))
        rng = np.random.default_rng(1)
        ended = np.zeros(n, dtype=bool)
        autoresets = 0
        for t in range(250):
            actions = rng.integers(2, size=n)
            got = remote.step(actions)
            want = local.step(actions)
            assert_same(got, want)
            np.testing.assert_array_equal(remote.autoreset, ended)  # next-step autoreset
            autoresets += int(ended.sum())
            ended = got[2] | got[3]
            if t == 120:  # a list seed mid-run resets every copy
                obs_r, info_r = remote.reset(seed=[5, None, 6, None])
                obs_l, info_l = local.reset(seed=[5, None, 6, None])
                assert_same((obs_r, info_r), (obs_l, info_l))
                ended[:] = False
        assert autoresets >= 8
    finally:
        remote.close()
        local.close()
    assert remote.closed
    assert remote.instance_id not in open_instances(url)


@pytest.mark.parametrize("tensor_encoding", ["auto", "base64"])
def test_vector_of_every_space_kind_matches_sync_vector_env(url, tensor_encoding):
    n = 3
    remote = RemoteVectorEnv("test/Spaces-v0", num_envs=n, url=url, tensor_encoding=tensor_encoding)
    local = SyncVectorEnv([lambda: gymnasium.make("test/Spaces-v0")] * n, autoreset_mode=AutoresetMode.NEXT_STEP)
    try:
        assert remote.observation_space == local.observation_space
        assert remote.action_space == local.action_space
        assert_same(remote.reset(seed=9), local.reset(seed=9))
        local.action_space.seed(4)
        for _ in range(8):  # episodes are 3 steps: two autoresets per copy
            actions = local.action_space.sample()
            assert_same(remote.step(actions), local.step(actions))
    finally:
        remote.close()
        local.close()


def test_vector_render(url):
    envs = RemoteVectorEnv("CartPole-v1", num_envs=2, url=url, render_mode="rgb_array")
    try:
        envs.reset(seed=0)
        frames = envs.render()
        assert len(frames) == 2 and all(f.shape[2] == 3 and f.dtype == np.uint8 for f in frames)
        np.testing.assert_array_equal(envs.render_copy(1), frames[1])
    finally:
        envs.close()


# --------------------------------------------------------------------- errors


def test_unknown_env(url):
    with pytest.raises(RemoteError) as caught:
        RemoteEnv("NoSuchEnv-v0", url=url)
    e = caught.value
    assert e.code == "unknown_env" and e.status == 404
    assert isinstance(e, errors.UnknownEnv)
    assert e.body()["env_id"] == "NoSuchEnv-v0" == e.extra["env_id"]
    assert e.detail and "unknown_env" in str(e)


def test_problem_codes_map_onto_errors_classes(url):
    with pytest.raises(errors.InvalidKwargs) as caught:
        RemoteEnv("CartPole-v1", url=url, kwargs={"no_such_kwarg": 1})
    assert caught.value.extra["field"]
    with pytest.raises(errors.InvalidRequest):
        RemoteEnv("CartPole-v1", url=url, observation={"mode": "sideways"})

    env = RemoteEnv("CartPole-v1", url=url)
    try:
        with pytest.raises(errors.NotReset):
            env.step(0)
        env.reset(seed=0)
        with pytest.raises(errors.InvalidAction) as caught:
            env.step(5)
        assert isinstance(caught.value, RemoteError)
        assert caught.value.extra["reason"] == "out_of_bounds"
        with pytest.raises(errors.NoQStar):
            env.q_star(0.9)
        while True:
            _, _, terminated, truncated, _ = env.step(0)
            if terminated or truncated:
                break
        with pytest.raises(errors.EpisodeEnded) as caught:
            env.step(0)
        assert caught.value.status == 409
        assert env.info()["status"] == "needs_reset"
    finally:
        env.close()


def test_close_is_idempotent_and_final(url):
    env = RemoteEnv("CartPole-v1", url=url)
    instance_id = env.instance_id
    assert instance_id in open_instances(url)
    env.close()
    env.close()
    assert instance_id not in open_instances(url)
    with pytest.raises(RuntimeError):
        env.reset()


def test_garbage_collection_deletes_the_instance(url):
    env = RemoteEnv("CartPole-v1", url=url)
    instance_id = env.instance_id
    del env
    gc.collect()
    assert instance_id not in open_instances(url)


def test_an_instance_the_server_forgot_counts_as_closed(url):
    env = RemoteEnv("CartPole-v1", url=url)
    Session(url).request("DELETE", f"/v1/instances/{env.instance_id}")
    with pytest.raises(errors.UnknownInstance):
        env.reset()
    env.close()  # no error: it is gone already


def test_token():
    server = Server("--token", "tok-123")
    url = server.url
    try:
        with pytest.raises(errors.Unauthorized) as caught:
            RemoteEnv("CartPole-v1", url=url)
        assert caught.value.headers.get("www-authenticate", "").startswith("Bearer")
        env = RemoteEnv("CartPole-v1", url=url, token="tok-123")
        env.reset(seed=0)
        env.step(1)
        env.close()
    finally:
        server.stop()
