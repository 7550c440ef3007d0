from concurrent.futures import ThreadPoolExecutor

import gymnasium
import numpy as np
import pytest
from env_server.catalog import Catalog, ObservationConfig
from env_server.client import RemoteEnv
from env_server.tasks import grasp
from env_server.tasks.grasp import RobotGraspDiscreteEnv, RobotGraspEnv
from gymnasium.utils.env_checker import check_env

IDS = ["RobotGrasp-v0", "RobotGraspDiscrete-v0"]
OPEN, CLOSE = 6, 7  # discrete actions


def scripted(obs, phase):
    """Continuous: over the block at the current height, down to it, close for three steps, lift."""
    rel = obs[7:10]  # block centre minus grip point
    if phase["name"] == "over" and np.abs(rel[:2]).max() < 0.003:
        phase["name"] = "down"
    if phase["name"] == "down" and rel[2] > -0.003:
        phase["name"] = "close"
    if phase["name"] == "close":
        phase["closed"] = phase.get("closed", 0) + 1
        if phase["closed"] > 3:
            phase["name"] = "lift"
    action = {
        "over": [*rel[:2] / grasp.MOVE, 0, 1],
        "down": [*rel / grasp.MOVE, 1],
        "close": [0, 0, 0, -1],
        "lift": [0, 0, 1, -1],
    }[phase["name"]]
    return np.clip(action, -1, 1).astype(np.float32)


def scripted_discrete(obs, phase):
    """Discrete: the same plan in whole moves, stopping within half a move of the block."""
    rel = obs[7:10]
    if phase["name"] == "over":
        axis = int(np.argmax(np.abs(rel[:2])))
        if abs(rel[axis]) > grasp.MOVE / 2:
            return 2 * axis + int(rel[axis] < 0)
        phase["name"] = "down"
    if phase["name"] == "down":
        if rel[2] < -grasp.MOVE / 2:
            return 5
        phase["name"] = "lift"
        return CLOSE
    return 4


def rollout(env_id, policy, seed):
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    phase, rewards, infos = {"name": "over"}, [], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, phase))
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            env.close()
            return np.array(rewards), infos, terminated, truncated


@pytest.mark.filterwarnings("ignore:.*infinity")  # positions are unbounded, as in gymnasium's MuJoCo envs
@pytest.mark.parametrize("env_id", IDS)
def test_env_checker_passes(env_id):
    env = gymnasium.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


def test_spaces():
    assert RobotGraspEnv().action_space == gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert RobotGraspDiscreteEnv().action_space == gymnasium.spaces.Discrete(8)
    space = RobotGraspEnv().observation_space
    assert space.shape == (10,) and space.dtype == np.float32


def test_without_the_block_the_observation_is_the_grippers_own():
    full, _ = RobotGraspEnv().reset(seed=2)
    env = RobotGraspEnv(observe_block=False)
    assert env.observation_space.shape == (4,)
    obs, _ = env.reset(seed=2)
    np.testing.assert_array_equal(obs, full[:4])
    assert env.step(np.zeros(4, np.float32))[0].shape == (4,)


def test_reset_opens_the_gripper_above_a_resting_block():
    env = RobotGraspEnv(block_range=0.08)
    blocks = []
    for seed in range(50):
        obs, info = env.reset(seed=seed)
        np.testing.assert_allclose(obs[:4], [*grasp.START, 0.09], atol=1e-6)
        np.testing.assert_allclose(obs[7:], obs[4:7] - obs[:3], atol=1e-6)
        assert obs[6] == pytest.approx(grasp.BLOCK_HALF, abs=1e-6) and np.abs(obs[4:6]).max() <= 0.08
        assert info["is_success"] is False and info["grasped"] is False
        blocks.append(obs[4:6])
    assert len({tuple(b) for b in np.round(blocks, 6)}) == 50


def test_moves_are_move_sized_and_stay_in_the_workspace():
    env = RobotGraspEnv()
    obs, _ = env.reset(seed=0)
    moved, *_ = env.step(np.array([1, -0.5, 0.25, 1], np.float32))
    np.testing.assert_allclose(moved[:3] - obs[:3], [0.02, -0.01, 0.005], atol=5e-4)
    for _ in range(30):
        obs, *_ = env.step(np.array([1, 1, 1, 1], np.float32))
    np.testing.assert_allclose(obs[:3], [0.15, 0.15, 0.2], atol=1e-3)
    for _ in range(30):
        obs, *_ = env.step(np.array([-1, -1, -1, 1], np.float32))
    np.testing.assert_allclose(obs[:3], [-0.15, -0.15, 0.022], atol=1e-3)


def test_discrete_moves_keep_the_fingers_as_set():
    env = RobotGraspDiscreteEnv()
    obs, _ = env.reset(seed=0)
    for action, delta in enumerate([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]):
        before = obs
        obs, *_ = env.step(action)
        assert grasp.ACTIONS[action] == ("+" if sum(delta) > 0 else "-") + "xyz"[np.flatnonzero(delta)[0]]
        np.testing.assert_allclose(obs[:3] - before[:3], grasp.MOVE * np.array(delta), atol=5e-4)
        assert obs[3] == pytest.approx(0.09, abs=1e-3)  # still open
    for _ in range(3):
        obs, *_ = env.step(CLOSE)
    assert obs[3] < 1e-3
    before = obs
    obs, *_ = env.step(4)
    assert obs[3] < 1e-3 and obs[2] == pytest.approx(before[2] + grasp.MOVE, abs=5e-4)
    for _ in range(3):
        obs, *_ = env.step(OPEN)
    assert obs[3] == pytest.approx(0.09, abs=1e-3)


@pytest.mark.parametrize("env_id, policy", [("RobotGrasp-v0", scripted), ("RobotGraspDiscrete-v0", scripted_discrete)])
@pytest.mark.parametrize("seed", range(4))
def test_a_scripted_grasp_lifts_the_block_and_terminates(env_id, policy, seed):
    rewards, infos, terminated, truncated = rollout(env_id, policy, seed)
    assert terminated and not truncated and len(rewards) < 25
    assert infos[-1]["is_success"] and infos[-1]["grasped"] and infos[-1]["block_rise"] >= 0.05
    assert not any(info["is_success"] for info in infos[:-1])
    assert rewards[-1] > -0.1 and rewards[0] < -0.9


@pytest.mark.parametrize("seed", range(4))
def test_reward_rises_along_the_scripted_approach(seed):
    rewards, infos, *_ = rollout("RobotGrasp-v0", scripted, seed)
    assert np.diff(rewards).min() > -1e-3, rewards
    grasped = [info["grasped"] for info in infos]
    first = grasped.index(True)
    assert all(grasped[first:])  # held from closing to the end
    assert rewards[first] - rewards[first - 1] > 0.3  # the grasp term is a third


def test_reward_is_the_mean_of_its_terms_minus_one():
    env = RobotGraspEnv()
    env.reset(seed=3)
    _, reward, terminated, _, info = env.step(np.zeros(4, np.float32))
    assert reward == pytest.approx((1 - np.tanh(10 * info["distance"])) / 3 - 1)
    assert not terminated and not info["grasped"]


def test_lifting_with_open_fingers_leaves_the_block():
    env = RobotGraspEnv()
    obs, _ = env.reset(seed=1)
    phase = {"name": "over"}
    while phase["name"] != "close":
        obs, *_ = env.step(scripted(obs, phase))
    for _ in range(10):
        obs, reward, terminated, _, info = env.step(np.array([0, 0, 1, 1], np.float32))
    assert not terminated and not info["grasped"] and info["block_rise"] < 1e-3
    assert reward < -2 / 3


def test_closed_fingers_pressed_on_the_blocks_top_are_no_grasp():
    # What BT DDPG learned before holds were defined: close, come down on the block, stay.
    env = RobotGraspEnv(block_range=0.05)
    obs, _ = env.reset(seed=2)
    for _ in range(15):
        over = np.clip(obs[7:9] / grasp.MOVE, -1, 1)
        obs, reward, _, _, info = env.step(np.array([*over, -1, -1], np.float32))
    assert env._fingers <= env._touching_block()  # both fingers on the block ...
    assert not info["grasped"]  # ... but from above
    assert reward == pytest.approx((1 - np.tanh(10 * info["distance"])) / 3 - 1)


def test_time_limit_truncates_at_50_steps():
    env = gymnasium.make("RobotGraspDiscrete-v0")
    env.reset(seed=0)
    for step in range(1, 51):
        _, _, terminated, truncated, _ = env.step(OPEN)
        assert not terminated and truncated == (step == 50)


def test_seeds_reproduce_trajectories_and_images():
    def run(seed):
        env = RobotGraspEnv(render_mode="rgb_array")
        env.action_space.seed(0)
        observations, frames = [env.reset(seed=seed)[0]], [env.render()]
        for _ in range(15):
            observations.append(env.step(env.action_space.sample())[0])
            frames.append(env.render())
        env.close()
        return np.array(observations), np.array(frames)

    obs, frames = run(4)
    assert frames.shape == (16, 84, 84, 3) and frames.dtype == np.uint8
    again = run(4)
    np.testing.assert_array_equal(obs, again[0])
    np.testing.assert_array_equal(frames, again[1])
    assert not np.array_equal(obs, run(5)[0])


def test_the_camera_sees_the_block_where_it_is():
    env = RobotGraspEnv(render_mode="rgb_array")
    centres = []
    for x in (-0.1, 0.0, 0.1):
        env.reset(seed=0)
        qpos = env.data.qpos.copy()
        qpos[5:7] = [x, 0.0]  # the block's free joint follows the hand's 3 and the fingers' 2
        env.set_state(qpos, env.data.qvel)
        frame = env.render().astype(int)
        red = (frame[..., 0] > 150) & (frame[..., 1] < 100) & (frame[..., 2] < 100)
        assert red.sum() >= 20
        centres.append(np.argwhere(red)[:, 1].mean())
    env.close()
    assert centres[0] < centres[1] - 10 < centres[2] - 20


def test_frames_are_right_from_any_thread():
    # The server steps an instance on whichever worker thread is free, beside other envs' GL contexts.
    envs = [RobotGraspEnv(render_mode="rgb_array") for _ in range(2)]
    for seed, env in enumerate(envs):
        env.reset(seed=seed)
    here = [env.render() for env in envs]
    with ThreadPoolExecutor(1) as pool:
        there = [pool.submit(env.render).result() for env in envs]
    for a, b in zip(here, there):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(*here) and here[0].mean() > 50
    for env in envs:
        env.close()


@pytest.mark.parametrize("kwargs", [{"block_range": 0.2}, {"block_range": -0.1}, {"lift_height": 0.0}])
def test_bad_kwargs_are_refused(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RobotGraspEnv(**kwargs)


def test_the_catalog_renders_at_the_asked_size():
    entry = Catalog().get("RobotGrasp-v0")
    assert entry.heavy and entry.supports_pixels and entry.reward_range == (-1.0, 0.0)
    env = entry.make(entry.validate_kwargs({}), ObservationConfig(mode="pixels", width=64, height=48))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (48, 64, 3) and env.unwrapped.render().shape == (48, 64, 3)  # no resize
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_pixels_through_the_server_are_the_cameras_frames(server, env_id):
    kwargs = {"block_range": 0.05, "observe_block": False}
    remote = RemoteEnv(env_id, url=server.url, observation={"mode": "both"}, kwargs=kwargs)
    local = gymnasium.make(env_id, render_mode="rgb_array", **kwargs)
    assert remote.observation_space["pixels"] == gymnasium.spaces.Box(0, 255, (84, 84, 3), np.uint8)
    assert remote.observation_space["state"].shape == (4,)
    obs, _ = remote.reset(seed=7)
    expected, _ = local.reset(seed=7)
    remote.action_space.seed(1)
    for _ in range(5):
        assert obs["pixels"].dtype == np.uint8 and obs["pixels"].shape == (84, 84, 3)
        np.testing.assert_array_equal(obs["state"], expected)
        np.testing.assert_array_equal(obs["pixels"], local.render())
        action = remote.action_space.sample()
        obs, reward, *_ = remote.step(action)
        expected, local_reward, *_ = local.step(action)
        assert reward == local_reward
    remote.close()
    local.close()


def test_the_server_refuses_actions_outside_the_spaces(client):
    iid = client.create("RobotGrasp-v0")
    client.reset(iid, seed=0)
    r = client.post(f"/v1/instances/{iid}/step", {"action": [0.0, 0.0, 0.0, 1.5]})
    assert r.status == 422 and r.json["code"] == "invalid_action"
    assert (r.json["field"], r.json["value"], r.json["reason"]) == ("action[3]", 1.5, "out_of_bounds")
    assert r.json["detail"] == "action[3] = 1.5 is above the high 1.0"
    r = client.post(f"/v1/instances/{iid}/step", {"action": [0.0, 0.0, 1.0]})
    assert r.status == 422 and (r.json["code"], r.json["reason"]) == ("invalid_action", "wrong_shape")
    assert r.json["detail"] == "action has shape [3], expected [4]"
    assert client.ok("GET", f"/v1/instances/{iid}")["episode_steps"] == 0
    iid = client.create("RobotGraspDiscrete-v0")
    client.reset(iid, seed=0)
    r = client.post(f"/v1/instances/{iid}/step", {"action": 8})
    assert r.status == 422 and (r.json["field"], r.json["reason"]) == ("action", "out_of_bounds")
    assert client.ok("GET", f"/v1/instances/{iid}")["episode_steps"] == 0
    assert client.step(iid, CLOSE)["terminated"] is False


def test_the_server_refuses_bad_kwargs(client):
    r = client.post("/v1/instances", {"env_id": "RobotGrasp-v0", "kwargs": {"lift_height": 0.5}})
    assert r.status == 422 and (r.json["code"], r.json["field"]) == ("invalid_kwargs", "kwargs.lift_height")
    r = client.post("/v1/instances", {"env_id": "RobotGraspDiscrete-v0", "kwargs": {"gravity": 1.0}})
    assert r.status == 422 and (r.json["code"], r.json["field"]) == ("invalid_kwargs", "kwargs.gravity")
