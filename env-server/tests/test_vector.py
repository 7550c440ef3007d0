"""Vector instances against gymnasium's own vector envs on the same seeds."""

import functools

import gymnasium
import numpy as np
import plugin_envs
import pytest
from env_server import spaces, tensors
from gymnasium.vector import AutoresetMode, SyncVectorEnv


def _local(env_fn, n):
    return SyncVectorEnv([env_fn] * n, autoreset_mode=AutoresetMode.NEXT_STEP)


@pytest.mark.parametrize("vectorization", ["sync", "async"])
def test_autoreset_trajectories_match_gymnasium(client, vectorization):
    n, steps = 3, 60 if vectorization == "sync" else 25
    iid = client.create("CartPole-v1", num_envs=n, seed=5, vectorization=vectorization)
    instance = client.ok("GET", f"/v1/instances/{iid}")
    assert instance["vectorization"] == vectorization and instance["num_envs"] == n
    assert instance["observation_space"]["shape"] == [4] and instance["max_episode_steps"] == 500
    local = _local(functools.partial(gymnasium.make, "CartPole-v1"), n)
    obs, _ = local.reset(seed=5)
    remote = client.reset(iid)
    np.testing.assert_array_equal(tensors.decode(remote["observation"], "obs"), obs)
    assert client.ok("GET", f"/v1/instances/{iid}")["status"] == "running"
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    autoresets = 0
    for _ in range(steps):
        # Pushing mostly one way ends episodes quickly, so copies autoreset.
        actions = (rng.random(n) < 0.9).astype(np.int64)
        obs, reward, terminated, truncated, _ = local.step(actions)
        r = client.step(iid, actions.tolist())
        np.testing.assert_array_equal(tensors.decode(r["observation"], "obs"), obs)
        assert r["reward"] == tensors.encode(reward.astype(np.float64))
        assert (r["terminated"], r["truncated"]) == (terminated.tolist(), truncated.tolist())
        assert r["autoreset"] == done.tolist()
        autoresets += sum(r["autoreset"])
        for i in np.flatnonzero(done):
            assert r["reward"]["data"][i] == 0.0
        done = terminated | truncated
    assert autoresets >= 2
    local.close()
    assert client.request("DELETE", f"/v1/instances/{iid}").status == 204


def test_seed_list_seeds_each_copy_and_int_seed_is_s_plus_i(client):
    iid = client.create("CartPole-v1", num_envs=3)
    listed = tensors.decode(client.reset(iid, seed=[4, None, 9])["observation"], "obs")
    single = [gymnasium.make("CartPole-v1").reset(seed=s)[0] for s in (4, 9)]
    np.testing.assert_array_equal(listed[[0, 2]], np.stack(single))
    counted = tensors.decode(client.reset(iid, seed=20)["observation"], "obs")
    expected = [gymnasium.make("CartPole-v1").reset(seed=20 + i)[0] for i in range(3)]
    np.testing.assert_array_equal(counted, np.stack(expected))
    r = client.post(f"/v1/instances/{iid}/reset", {"seed": [1, 2]})
    assert r.status == 400 and r.json["field"] == "seed"


def test_batched_dict_and_tuple_values(client):
    n = 2
    iid = client.create("test/Spaces-v0", num_envs=n, seed=1, tensor_encoding="json")
    local = _local(plugin_envs.SpacesEnv, n)
    obs, _ = local.reset(seed=1)
    encode = spaces.encoder(local.observation_space, "json")
    assert client.reset(iid)["observation"] == encode(obs)
    local.action_space.seed(3)
    for _ in range(4):  # episodes last 3 steps: the fourth is an autoreset
        actions = local.action_space.sample()
        obs, reward, *_ = local.step(actions)
        wire = spaces.encoder(local.action_space, "base64")(actions)
        r = client.step(iid, wire)
        assert r["observation"] == encode(obs)
        assert r["reward"]["data"] == reward.tolist()
    assert r["autoreset"] == [True, True]


def test_vector_render_picks_a_copy(client):
    iid = client.create("CartPole-v1", num_envs=2, seed=0)
    client.reset(iid)
    frames = [client.ok("GET", f"/v1/instances/{iid}/render?index={i}")["frame"] for i in (0, 1)]
    frames = [tensors.decode(f, "frame") for f in frames]
    assert frames[0].shape == (400, 600, 3) and not np.array_equal(frames[0], frames[1])
    r = client.get(f"/v1/instances/{iid}/render?index=2")
    assert r.status == 400 and r.json["field"] == "index"


def test_vector_action_errors_name_the_copy(client):
    iid = client.create("CartPole-v1", num_envs=3)
    client.reset(iid, seed=0)
    r = client.post(f"/v1/instances/{iid}/step", {"action": [0, 2, 1]})
    assert r.status == 422 and (r.json["field"], r.json["reason"]) == ("action[1]", "out_of_bounds")
    r = client.post(f"/v1/instances/{iid}/step", {"action": [0, 1]})
    assert r.status == 422 and r.json["reason"] == "wrong_shape"


def test_auto_vectorization_is_async_for_pixels_only(client):
    state = client.create("CartPole-v1", num_envs=2)
    assert client.ok("GET", f"/v1/instances/{state}")["vectorization"] == "sync"
    pixels = client.create("CartPole-v1", num_envs=2, seed=0, observation={"mode": "pixels", "width": 16, "height": 12})
    instance = client.ok("GET", f"/v1/instances/{pixels}")
    assert instance["vectorization"] == "async"
    assert instance["observation_space"]["shape"] == [12, 16, 3]
    obs = tensors.decode(client.reset(pixels)["observation"], "obs")
    assert obs.shape == (2, 12, 16, 3) and obs.dtype == np.uint8
    frame = tensors.decode(client.ok("GET", f"/v1/instances/{pixels}/render?index=1")["frame"], "f")
    assert frame.shape == (400, 600, 3)
    for iid in (state, pixels):
        assert client.request("DELETE", f"/v1/instances/{iid}").status == 204
