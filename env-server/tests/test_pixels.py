import gymnasium
import numpy as np
import pytest
from env_server import catalog, errors
from env_server.catalog import ObservationConfig
from gymnasium import spaces


class NoRender(gymnasium.Env):
    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {}


gymnasium.register("test_pixels/NoRender-v0", entry_point=NoRender)

CATALOG = catalog.Catalog(catalog.DEFAULT_ALLOWLIST + ["test_pixels/*"])


def make(env_id, **observation):
    entry = CATALOG.get(env_id)
    return entry.make(entry.validate_kwargs({}), ObservationConfig(**observation))


@pytest.mark.parametrize(
    "observation, shape",
    [
        ({}, (84, 84, 3)),
        ({"width": 64, "height": 48}, (48, 64, 3)),
        ({"grayscale": True}, (84, 84)),
        ({"frame_stack": 4}, (4, 84, 84, 3)),
        ({"grayscale": True, "frame_stack": 3}, (3, 84, 84)),
    ],
)
def test_pixel_shapes(observation, shape):
    env = make("CartPole-v1", mode="pixels", **observation)
    assert env.observation_space == spaces.Box(0, 255, shape, np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs.shape == shape and obs.dtype == np.uint8 and obs in env.observation_space
    obs, *_ = env.step(0)
    assert obs.shape == shape and obs.std() > 0
    env.close()


def test_pixels_are_the_resized_render():
    env = make("CartPole-v1", mode="pixels", width=60, height=40)
    obs, _ = env.reset(seed=0)
    frame = env.unwrapped.render()  # 400 x 600
    assert frame.shape == (400, 600, 3)
    # Area interpolation by 10: each pixel is the mean of a 10 x 10 block.
    block = frame[:10, 290:300].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(obs[0, 29], block, atol=1)


def test_grayscale_weights_the_channels():
    rgb = make("CartPole-v1", mode="pixels")
    gray = make("CartPole-v1", mode="pixels", grayscale=True)
    a, _ = rgb.reset(seed=0)
    b, _ = gray.reset(seed=0)
    expected = a.astype(np.float64) @ [0.299, 0.587, 0.114]
    assert np.abs(b - expected).max() <= 1


def test_frame_stack_keeps_the_last_k_frames():
    env = make("CartPole-v1", mode="pixels", frame_stack=3)
    first, _ = env.reset(seed=0)
    assert all(np.array_equal(first[0], first[i]) for i in range(3))  # padded with the reset frame
    obs = [env.step(1)[0] for _ in range(2)][-1]
    np.testing.assert_array_equal(obs[0], first[2])
    assert not np.array_equal(obs[2], obs[0])


def test_both_nests_the_state_beside_the_pixels():
    env = make("CartPole-v1", mode="both", grayscale=True)
    space = env.observation_space
    assert list(space) == ["state", "pixels"]
    assert space["state"] == make("CartPole-v1").observation_space
    assert space["pixels"] == spaces.Box(0, 255, (84, 84), np.uint8)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["state"], np.asarray(env.unwrapped.state, np.float32))
    assert obs in space


def test_dm_control_renders_at_the_requested_size():
    env = make("dm_control/reacher/easy", mode="pixels", width=64, height=48)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (48, 64, 3)
    assert env.unwrapped.render().shape == (48, 64, 3)  # no resize needed
    env.close()


def test_dm_control_flatten_and_both():
    state = make("dm_control/reacher/easy", flatten=True)
    assert state.observation_space == spaces.Box(-np.inf, np.inf, (6,), np.float32)
    obs, _ = state.reset(seed=1)
    raw, _ = make("dm_control/reacher/easy").reset(seed=1)
    expected = np.concatenate([raw["position"], raw["to_target"], raw["velocity"]]).astype(np.float32)
    np.testing.assert_array_equal(obs, expected)

    both = make("dm_control/reacher/easy", mode="both", flatten=True, frame_stack=2)
    space = both.observation_space
    assert list(space) == ["state", "pixels"]
    assert space["state"].shape == (2, 6) and space["pixels"].shape == (2, 84, 84, 3)
    obs, _ = both.reset(seed=1)
    assert obs in space
    state.close()
    both.close()


def test_mujoco_gymnasium_env_renders_at_the_requested_size():
    env = make("Reacher-v5", mode="pixels", width=32, height=32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (32, 32, 3) and env.unwrapped.render().shape == (32, 32, 3)
    env.close()


def test_pixels_of_an_env_that_cannot_render_are_refused():
    assert not CATALOG.get("test_pixels/NoRender-v0").supports_pixels
    for mode in ("pixels", "both"):
        with pytest.raises(errors.PixelsUnsupported) as e:
            make("test_pixels/NoRender-v0", mode=mode)
        assert e.value.extra == {"env_id": "test_pixels/NoRender-v0"}
    assert make("test_pixels/NoRender-v0").reset()[0].shape == (1,)


def test_flatten_leaves_non_dict_observations_alone():
    env = make("CartPole-v1", flatten=True)
    assert env.observation_space.shape == (4,)
