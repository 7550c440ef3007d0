"""Several clients at once, from threads."""

import threading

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


def test_a_slow_offloaded_step_does_not_hold_up_a_light_env(make_client):
    slow, light = make_client(), make_client()
    # Async vector instances wait on worker pipes off the event loop, as heavy envs do.
    iid = slow.create("test/Slow-v0", num_envs=1, vectorization="async")
    slow.reset(iid, seed=0)
    cartpole = light.create("CartPole-v1", seed=0)
    light.reset(cartpole)
    done = threading.Event()
    light_steps = []

    def step_slow():
        slow.step(iid, [0])  # sleeps 0.5 s in the worker
        done.set()

    def step_light():
        while not done.is_set():
            r = light.step(cartpole, len(light_steps) % 2)
            light_steps.append(r)
            if r["terminated"] or r["truncated"]:
                light.reset(cartpole)

    _run_threads([step_slow, step_light])
    assert len(light_steps) > 20
