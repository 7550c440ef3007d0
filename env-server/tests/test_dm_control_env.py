import dm_env
import numpy as np
import pytest
from env_server import pixels
from env_server.dm_control_env import DmControlEnv, default_time_limit
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env


@pytest.fixture(scope="module")
def reacher():
    env = DmControlEnv("reacher", "easy")
    yield env
    env.close()


@pytest.fixture(scope="module")
def lift_vision():
    env = DmControlEnv("manipulation", "lift_brick_vision")
    yield env
    env.close()


@pytest.mark.filterwarnings("ignore:.*infinity")  # dm_control's specs are unbounded
def test_env_checker_passes_on_reacher(reacher):
    check_env(reacher)


def test_reacher_spaces_follow_the_specs(reacher):
    space = reacher.observation_space
    assert list(space) == ["position", "to_target", "velocity"]
    assert all(sub.shape == (2,) and sub.dtype == np.float64 for sub in space.values())
    assert reacher.action_space == spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert reacher.max_episode_steps == 1000 and default_time_limit("reacher", "easy") == 20.0


def test_scalar_observations_become_shape_one():
    env = DmControlEnv("walker", "walk")
    assert env.observation_space["height"].shape == (1,)
    obs, _ = env.reset(seed=0)
    assert obs["height"].shape == (1,) and obs in env.observation_space
    env.close()


def test_time_limit_ends_truncated_with_discount_one():
    env = DmControlEnv("reacher", "easy", time_limit=0.1)  # 5 control steps of 0.02 s
    assert env.max_episode_steps == 5
    env.reset(seed=0)
    results = [env.step(np.zeros(2, np.float32)) for _ in range(5)]
    assert [r[2:4] for r in results] == [(False, False)] * 4 + [(False, True)]
    assert all(r[4] == {"discount": 1.0} for r in results)
    env.close()


def test_discount_zero_ends_terminated(reacher, monkeypatch):
    obs, _ = reacher.reset(seed=0)
    last = dm_env.termination(reward=None, observation=dict(reacher._env.task.get_observation(reacher._env.physics)))
    monkeypatch.setattr(reacher._env, "step", lambda action: last)
    _, reward, terminated, truncated, info = reacher.step(np.zeros(2, np.float32))
    assert (reward, terminated, truncated, info) == (0.0, True, False, {"discount": 0.0})


def _trajectory(env, seed, actions):
    out = [env.reset(seed=seed)[0]]
    out += [env.step(a)[0] for a in actions]
    return out


def _same(a, b):
    return all(np.array_equal(x[key], y[key]) for x, y in zip(a, b) for key in x)


def test_seeds_reproduce_trajectories(reacher):
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 2)).astype(np.float32)
    first = _trajectory(reacher, 7, actions)
    other = _trajectory(reacher, 8, actions)
    again = _trajectory(reacher, 7, actions)
    assert _same(first, again) and not _same(first, other)


def test_render_uses_the_requested_size():
    env = DmControlEnv("cartpole", "balance", render_height=48, render_width=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_manipulation_vision_spaces_drop_the_buffer_axis(lift_vision):
    space = lift_vision.observation_space
    assert list(space)[0] == "front_close"
    assert space["front_close"] == spaces.Box(0, 255, (84, 84, 3), np.uint8)
    assert space["jaco_arm/joints_pos"].shape == (6, 2)
    assert lift_vision.action_space.shape == (9,) and lift_vision.max_episode_steps == 250
    obs, _ = lift_vision.reset(seed=0)
    assert obs in space and obs["front_close"].std() > 0


def test_manipulation_seeds_replay_even_stateful_tasks():
    # This task shuffles its brick order in place each episode: replaying a seed needs a reload.
    env = DmControlEnv("manipulation", "reassemble_5_bricks_random_order_features")
    action = np.zeros(env.action_space.shape, np.float32)
    first = _trajectory(env, 3, [action])
    again = _trajectory(env, 3, [action])
    assert _same(first, again)
    env.close()


def test_flatten_keeps_the_camera_image_apart(lift_vision):
    env = pixels.FlattenDict(lift_vision)
    space = env.observation_space
    assert list(space) == ["state", "pixels"]
    numeric = [key for key in lift_vision.observation_space if key != "front_close"]
    size = sum(int(np.prod(lift_vision.observation_space[key].shape)) for key in numeric)
    assert space["state"] == spaces.Box(-np.inf, np.inf, (size,), np.float32)
    raw, _ = lift_vision.reset()
    obs = env.observation(raw)
    np.testing.assert_array_equal(obs["pixels"], raw["front_close"])
    expected = np.concatenate([raw[key].ravel() for key in numeric]).astype(np.float32)
    np.testing.assert_array_equal(obs["state"], expected)
