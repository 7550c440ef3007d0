"""Every route of protocol/PROTOCOL.md against the session server."""

import base64
import os
import socket
from importlib.metadata import version

import gymnasium
import numpy as np
import plugin_envs
import pytest
from conftest import env_path
from env_server import spaces, tensors


def test_health(client):
    r = client.get("/v1/health")
    assert r.status == 200 and r.json == {"status": "ok"}
    assert r.headers["content-type"] == "application/json"


def test_no_cors_headers_and_preflights_are_refused(client):
    """A cross-origin page may send, but its browser shows it no answer and no preflight passes."""
    origin = {"Origin": "http://evil.example"}
    iid = client.create()
    answers = [
        client.get("/v1/info", headers=origin),
        client.post("/v1/instances", {"env_id": "CartPole-v1"}, headers=origin),
        client.post(f"/v1/instances/{iid}/reset", {}, headers=origin),
    ]
    client.created.append(answers[1].json["instance_id"])
    for method in ("POST", "DELETE"):
        preflight = client.request(
            "OPTIONS",
            f"/v1/instances/{iid}",
            headers={
                **origin,
                "Access-Control-Request-Method": method,
                "Access-Control-Request-Headers": "content-type",
            },
        )
        assert preflight.status == 405 and preflight.json["code"] == "method_not_allowed"
        answers.append(preflight)
    for r in answers:
        assert not [h for h in r.headers if h.startswith("access-control-")], r.headers


def test_websocket_upgrades_are_not_made(server):
    """Browsers open WebSockets to any origin without CORS; the server speaks plain HTTP only."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(
            b"GET /v1/health HTTP/1.1\r\nHost: localhost\r\nConnection: Upgrade\r\n"
            b"Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n"
            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nOrigin: http://evil.example\r\n\r\n"
        )
        data = b"".join(iter(lambda: s.recv(65536), b""))  # closed after the answer
    assert data.startswith(b"HTTP/1.1 200 ") and b"upgrade" not in data.lower()
    assert data.endswith(b'{"status":"ok"}')


def test_info(client):
    info = client.ok("GET", "/v1/info")
    assert info["protocol_version"] == "1.1" and info["server_version"] == "0.1.0"
    assert info["versions"]["numpy"] == version("numpy")
    assert info["versions"]["gymnasium"] == version("gymnasium")
    assert set(info["versions"]) == {"python", "numpy", "gymnasium", "mujoco", "dm_control"}
    limits = info["limits"]
    assert {
        name: limits[name]
        for name in ("max_instances", "max_num_envs", "max_body_bytes", "idle_timeout_s", "call_timeout_s")
    } == {
        "max_instances": 64,
        "max_num_envs": 256,
        "max_body_bytes": 8 * 1024 * 1024,
        "idle_timeout_s": 600.0,
        "call_timeout_s": 60.0,
    }
    cpus = os.cpu_count()
    assert info["budget"]["worker_processes"]["cap"] == 4 * cpus
    assert info["budget"]["instances"]["cap"] == 64
    assert info["auth_required"] is False and info["autoreset_mode"] == "next_step"


def test_env_list(client):
    envs = {e["id"]: e for e in client.ok("GET", "/v1/envs")["envs"]}
    assert {"CartPole-v1", "RobotGridWorld-v0", "test/Spaces-v0"} <= set(envs)
    assert "test/Hidden-v0" not in envs
    cartpole = envs["CartPole-v1"]
    assert set(cartpole) == {"id", "source", "description", "kwargs", "supports_pixels", "has_q_star"}
    assert cartpole["kwargs"]["sutton_barto_reward"]["default"] is False
    assert envs["RobotGridWorld-v0"]["has_q_star"] is True
    assert {e["source"] for e in envs.values()} <= {"gymnasium", "dm_control", "project"}


def test_env_spec_builds_the_env_once(client):
    spec = client.ok("GET", env_path("CartPole-v1"))
    local = gymnasium.make("CartPole-v1")
    assert spaces.from_json(spec["observation_space"]) == local.observation_space
    assert spaces.from_json(spec["action_space"]) == local.action_space
    assert spec["max_episode_steps"] == 500 and spec["reward_range"] == ["-inf", "inf"]
    assert client.get(env_path("CartPole-v1")).raw == client.get(env_path("CartPole-v1")).raw


def test_env_spec_with_a_slash_in_the_id_keeps_every_space_kind(client):
    spec = client.ok("GET", env_path("test/Spaces-v0"))
    assert spaces.from_json(spec["observation_space"]) == plugin_envs.SpacesEnv.observation_space
    assert list(spec["observation_space"]["spaces"]) == list(plugin_envs.SpacesEnv.observation_space.keys())
    assert spaces.from_json(spec["action_space"]) == plugin_envs.SpacesEnv.action_space
    assert spec["max_episode_steps"] is None


def test_create_get_list_delete(client):
    iid = client.create("CartPole-v1", seed=3)
    instance = client.ok("GET", f"/v1/instances/{iid}")
    assert instance["env_id"] == "CartPole-v1" and instance["instance_id"] == iid
    assert instance["kwargs"] == {"sutton_barto_reward": False}
    assert instance["num_envs"] is None and instance["vectorization"] == "none"
    assert instance["status"] == "needs_reset" and instance["episode_steps"] == 0
    assert instance["max_episode_steps"] == 500 and instance["autoreset_mode"] == "next_step"
    assert instance["idle_timeout_s"] == 600.0
    assert len(iid) == 16 and int(iid, 16) >= 0
    listed = [i["instance_id"] for i in client.ok("GET", "/v1/instances")["instances"]]
    assert iid in listed
    r = client.request("DELETE", f"/v1/instances/{iid}")
    assert r.status == 204 and r.raw == b""
    assert client.get(f"/v1/instances/{iid}").json["code"] == "unknown_instance"
    assert iid not in [i["instance_id"] for i in client.ok("GET", "/v1/instances")["instances"]]


def _trajectory_remote(client, iid, actions, seed=None):
    out = [client.reset(iid, **({} if seed is None else {"seed": seed}))["observation"]]
    for a in actions:
        r = client.step(iid, a)
        out.append((r["observation"], r["reward"], r["terminated"], r["truncated"]))
        if r["terminated"] or r["truncated"]:
            break
    return out


def _trajectory_local(env_id, actions, seed):
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    out = [tensors.encode(obs)]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append((tensors.encode(obs), float(reward), terminated, truncated))
        if terminated or truncated:
            break
    return out


def test_first_reset_uses_the_creation_seed_and_matches_gymnasium(client):
    actions = [int(a) for a in np.random.default_rng(0).integers(0, 2, 40)]
    iid = client.create("CartPole-v1", seed=11)
    remote = _trajectory_remote(client, iid, actions)
    assert remote == _trajectory_local("CartPole-v1", actions, seed=11)
    again = client.create("CartPole-v1")
    assert _trajectory_remote(client, again, actions, seed=11) == remote


def test_episode_end_then_step_is_episode_ended_and_changes_nothing(client):
    iid = client.create("CartPole-v1", seed=0)
    client.reset(iid)
    steps = 0
    while True:
        steps += 1
        r = client.step(iid, 1)
        if r["terminated"] or r["truncated"]:
            break
    assert r["terminated"] and steps < 100
    before = client.ok("GET", f"/v1/instances/{iid}")
    assert before["status"] == "needs_reset" and before["episode_steps"] == steps
    r = client.post(f"/v1/instances/{iid}/step", {"action": 1})
    assert r.status == 409 and r.json["code"] == "episode_ended" and r.json["instance_id"] == iid
    after = client.ok("GET", f"/v1/instances/{iid}")
    assert (after["status"], after["episode_steps"]) == ("needs_reset", steps)
    client.reset(iid)
    running = client.ok("GET", f"/v1/instances/{iid}")
    assert (running["status"], running["episode_steps"]) == ("running", 0)


def test_every_space_kind_over_the_wire(client):
    iid = client.create("test/Spaces-v0", seed=5, tensor_encoding="json")
    local = plugin_envs.SpacesEnv()
    obs, _ = local.reset(seed=5)
    remote = client.reset(iid)["observation"]
    assert remote == spaces.encoder(local.observation_space, "json")(obs)
    assert list(remote) == list(local.observation_space.keys())
    assert type(remote["z_discrete"]) is int and type(remote["tuple"]) is list
    action = [2, [0.5, -1.0], [1, 2], [1, 0], {"arm": [1.5], "grip": 1}]
    r = client.step(iid, action)
    obs, reward, *_ = local.step(
        (
            2,
            np.array([0.5, -1.0], np.float32),
            np.array([1, 2]),
            np.array([1, 0], np.int8),
            {"arm": np.array([1.5], np.float32), "grip": 1},
        )
    )
    assert r["observation"] == spaces.encoder(local.observation_space, "json")(obs)
    assert r["reward"] == reward == 2.0
    tensor_action = spaces.encoder(local.action_space, "base64")(local.action_space.sample())
    assert client.post(f"/v1/instances/{iid}/step", {"action": tensor_action}).status == 200


def test_base64_encoding_is_forced_on_request(client):
    iid = client.create("CartPole-v1", seed=1, tensor_encoding="base64")
    obs = client.reset(iid)["observation"]
    assert set(obs) == {"dtype", "shape", "b64"}
    local, _ = gymnasium.make("CartPole-v1").reset(seed=1)
    assert base64.b64decode(obs["b64"]) == local.astype("<f4").tobytes()


def test_info_values_become_json(client):
    iid = client.create("test/Raising-v0")
    client.reset(iid)
    r = client.step(iid, 0)
    assert r["reward"] == 0.5
    info = r["info"]
    assert info["note"] == "fine" and info["count"] == 3
    assert info["array"] == {"dtype": "int64", "shape": [3], "data": [0, 1, 2]}
    assert info["obj"].startswith("<object object at")


def test_render_matches_a_local_render(client):
    iid = client.create("CartPole-v1", seed=2)
    client.reset(iid)
    frame = client.ok("GET", f"/v1/instances/{iid}/render")["frame"]
    assert frame["dtype"] == "uint8" and frame["shape"] == [400, 600, 3]
    local = gymnasium.make("CartPole-v1", render_mode="rgb_array")
    local.reset(seed=2)
    np.testing.assert_array_equal(tensors.decode(frame, "frame"), local.render())


@pytest.mark.parametrize(
    "observation, shape",
    [
        ({"mode": "pixels", "width": 32, "height": 24}, [24, 32, 3]),
        ({"mode": "pixels", "width": 32, "height": 24, "grayscale": True}, [24, 32]),
        ({"mode": "pixels", "width": 16, "height": 16, "frame_stack": 2}, [2, 16, 16, 3]),
    ],
)
def test_pixel_observations(client, observation, shape):
    iid = client.create("CartPole-v1", seed=0, observation=observation)
    space = client.ok("GET", f"/v1/instances/{iid}")["observation_space"]
    assert space["type"] == "box" and space["shape"] == shape and space["dtype"] == "uint8"
    obs = tensors.decode(client.reset(iid)["observation"], "obs")
    assert list(obs.shape) == shape and obs.dtype == np.uint8 and obs.any()
    step = tensors.decode(client.step(iid, 0)["observation"], "obs")
    assert list(step.shape) == shape
    client.request("DELETE", f"/v1/instances/{iid}")


def test_both_observation_mode(client):
    iid = client.create("CartPole-v1", observation={"mode": "both", "width": 8, "height": 8})
    space = client.ok("GET", f"/v1/instances/{iid}")["observation_space"]
    assert space["type"] == "dict" and list(space["spaces"]) == ["state", "pixels"]
    obs = client.reset(iid, seed=0)["observation"]
    assert obs["state"]["shape"] == [4] and obs["pixels"]["shape"] == [8, 8, 3]


def test_q_star_of_the_grid_world(client):
    iid = client.create(
        "RobotGridWorld-v0", kwargs={"rows": 3, "cols": 3, "walls": [], "start": [0, 0], "goal": [2, 2]}
    )
    q = client.ok("GET", f"/v1/instances/{iid}/q_star?gamma=0.9")
    assert q["gamma"] == 0.9 and len(q["actions"]) == 4
    values = tensors.decode(q["q"], "q")
    cells = tensors.decode(q["cells"], "cells")
    assert values.dtype == np.float64 and values.shape == (9, 4) and cells.shape == (9, 2)
    assert tensors.decode(q["observations"], "o").dtype == np.float32
    assert len(q["terminal"]) == 9 and sum(q["terminal"]) == 1
    goal = q["terminal"].index(True)
    assert cells[goal].tolist() == [2, 2]
    start = cells.tolist().index([0, 0])
    # Four moves from the corner to the goal: the reward 1 comes on the fourth.
    assert values[start].max() == pytest.approx(0.9**3)


def test_dm_control_step_reports_the_discount(client):
    iid = client.create("dm_control/cartpole/balance", seed=0, kwargs={"time_limit": 0.05})
    instance = client.ok("GET", f"/v1/instances/{iid}")
    assert instance["max_episode_steps"] == 5
    client.reset(iid)
    action = {"dtype": "float32", "shape": [1], "data": [0.1]}
    for _ in range(5):
        r = client.step(iid, action)
        assert r["info"]["discount"] == 1.0
    assert r["truncated"] is True and r["terminated"] is False
    client.request("DELETE", f"/v1/instances/{iid}")
