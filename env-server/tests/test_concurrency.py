"""Several clients at once, from threads."""

import threading
import time
from pathlib import Path

import gymnasium
from env_server import tensors


def _run_threads(targets):
    failures = []

    def guard(fn):
        try:
            fn()
        except BaseException as e:  # reported to the test below
            failures.append(e)

    threads = [threading.Thread(target=guard, args=(fn,)) for fn in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not failures, failures


def test_clients_on_different_instances_get_their_own_trajectories(make_client):
    results = {}
    clients = [make_client() for _ in range(4)]

    def play(seed):
        c = clients[seed]
        iid = c.create("CartPole-v1", seed=seed)
        obs = [c.reset(iid)["observation"]]
        for t in range(60):
            r = c.step(iid, t % 2)
            obs.append(r["observation"])
            if r["terminated"] or r["truncated"]:
                break
        results[seed] = obs

    seeds = range(4)
    _run_threads([lambda s=s: play(s) for s in seeds])
    for seed in seeds:
        env = gymnasium.make("CartPole-v1")
        expected = [tensors.encode(env.reset(seed=seed)[0])]
        for t in range(len(results[seed]) - 1):
            expected.append(tensors.encode(env.step(t % 2)[0]))
        assert results[seed] == expected


def test_requests_to_one_instance_are_serialised(make_client):
    setup = make_client()
    iid = setup.create("test/Raising-v0")
    setup.reset(iid)
    clients = [make_client() for _ in range(3)]

    def hammer(c):
        for _ in range(40):
            c.step(iid, 0)

    _run_threads([lambda c=c: hammer(c) for c in clients])
    assert setup.ok("GET", f"/v1/instances/{iid}")["episode_steps"] == 120


def test_a_slow_offloaded_step_does_not_hold_up_a_light_env(start_server, tmp_path):
    # Slow-v0's step lasts until the gate file exists (plugins/plugin_envs.py).
    gate = tmp_path / "gate"
    server = start_server("--allow", "test/Slow-v0", env={"ENV_SERVER_TEST_GATE": str(gate)})
    slow, light = server.client(), server.client()
    # Async vector instances wait on worker pipes off the event loop, as heavy envs do.
    iid = slow.create("test/Slow-v0", num_envs=1, vectorization="async")
    slow.reset(iid, seed=0)
    cartpole = light.create("CartPole-v1", seed=0)
    light.reset(cartpole)
    light_steps = []

    def step_slow():
        slow.step(iid, [0])  # lasts until step_light opens the gate

    def step_light():
        try:
            deadline = time.monotonic() + 60  # only bounds the wait
            while not Path(f"{gate}.entered").exists():
                assert time.monotonic() < deadline, "the slow step never began"
                time.sleep(0.01)
            # The slow step is under way, and ends only once these have been answered:
            # a server that waited for it would answer none.
            for t in range(20):
                r = light.step(cartpole, t % 2)
                light_steps.append(r)
                if r["terminated"] or r["truncated"]:
                    light.reset(cartpole)
        finally:
            gate.touch()

    try:
        _run_threads([step_slow, step_light])
    finally:
        slow.close()
        light.close()
    assert len(light_steps) == 20
