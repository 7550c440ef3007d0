import gymnasium
import numpy as np
import pytest
from env_server.tasks import robot_arm
from env_server.tasks.robot_arm import Robot2DReachEnv
from gymnasium.utils.env_checker import check_env


def test_env_checker_passes():
    check_env(gymnasium.make("Robot2DReach-v0", render_mode="rgb_array").unwrapped)


def test_spaces():
    env = Robot2DReachEnv()
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.shape == (10,) and env.observation_space.dtype == np.float32


def test_observation_matches_the_kinematics():
    env = Robot2DReachEnv()
    obs, info = env.reset(seed=3)
    t1, t2 = env.theta
    tip = 0.1 * np.array([np.cos(t1) + np.cos(t1 + t2), np.sin(t1) + np.sin(t1 + t2)])
    expected = [np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2), 0, 0, *env.target, *(env.target - tip)]
    np.testing.assert_allclose(obs, expected, atol=1e-6)
    assert info["distance"] == pytest.approx(np.linalg.norm(env.target - tip))
    assert obs in env.observation_space


def test_actions_increment_joint_velocities_and_clip():
    env = Robot2DReachEnv()
    env.reset(seed=0)
    theta = env.theta.copy()
    obs, *_ = env.step(np.array([1.0, -0.5], np.float32))
    np.testing.assert_allclose(obs[4:6], [0.5, -0.25])
    np.testing.assert_allclose(env.theta, (theta + 0.05 * np.array([0.5, -0.25]) + np.pi) % (2 * np.pi) - np.pi)
    for _ in range(20):
        obs, *_ = env.step(np.array([1.0, -1.0], np.float32))
    np.testing.assert_allclose(obs[4:6], [4.0, -4.0])


def test_reward_is_minus_distance_minus_control_cost():
    env = Robot2DReachEnv(control_cost=0.1)
    env.reset(seed=1)
    action = np.array([0.3, -0.6], np.float32)
    _, reward, terminated, truncated, info = env.step(action)
    assert reward == pytest.approx(-info["distance"] - 0.1 * float(np.sum(action.astype(np.float64) ** 2)))
    assert (terminated, truncated) == (False, False)


def test_success_when_the_tip_is_on_the_target():
    env = Robot2DReachEnv(success_threshold=0.01)
    env.reset(seed=2)
    env.target = env.joints()[1] + [0.005, 0.0]
    _, reward, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert info["is_success"] is True and info["distance"] == pytest.approx(0.005)
    assert not terminated  # success does not end the episode
    env.target = env.joints()[1] + [0.02, 0.0]
    assert env.step(np.zeros(2, np.float32))[4]["is_success"] is False


def test_targets_are_reachable_and_vary():
    env = Robot2DReachEnv()
    targets = []
    for seed in range(300):
        env.reset(seed=seed)
        targets.append(env.target)
    targets = np.array(targets)
    radii = np.linalg.norm(targets, axis=1)
    assert radii.min() >= 0.05 and radii.max() <= 0.19
    assert len({tuple(t) for t in targets.round(6)}) == 300


def test_time_limit_truncates_at_100_steps():
    env = gymnasium.make("Robot2DReach-v0")
    env.reset(seed=0)
    for step in range(1, 101):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated and truncated == (step == 100)


def test_seeds_reproduce_trajectories():
    def run(seed):
        env = Robot2DReachEnv()
        env.action_space.seed(0)
        out = [env.reset(seed=seed)[0]]
        out += [env.step(env.action_space.sample())[0] for _ in range(10)]
        return np.array(out)

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


def test_render_is_an_rgb_image_showing_the_target():
    env = Robot2DReachEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (robot_arm.IMAGE_PX, robot_arm.IMAGE_PX, 3) and frame.dtype == np.uint8
    x = int(round(robot_arm.IMAGE_PX / 2 + env.target[0] * robot_arm.PX_PER_M))
    y = int(round(robot_arm.IMAGE_PX / 2 - env.target[1] * robot_arm.PX_PER_M))
    assert tuple(frame[y, x]) == (220, 40, 40)
