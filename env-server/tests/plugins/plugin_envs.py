"""Test-only gymnasium envs, loaded by test servers through ENV_SERVER_PLUGINS."""

import os
import time
from collections import OrderedDict
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces


class BadRepr:
    def __repr__(self):
        raise ValueError("no repr")


class RaisingEnv(gymnasium.Env):
    """Raises in step on action 1, in reset when options ask, and always in render.

    Reset with options {"bad_info": true} returns an info the server cannot encode.
    """

    metadata = {"render_modes": ["rgb_array"]}
    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, render_mode=None):
        self.render_mode = render_mode

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and options.get("raise"):
            raise RuntimeError("reset asked to raise")
        info = {"bad": BadRepr()} if options and options.get("bad_info") else {}
        return np.zeros(1, np.float32), info

    def step(self, action):
        if action == 1:
            raise RuntimeError("step asked to raise")
        info = {"note": "fine", "count": np.int64(3), "array": np.arange(3), "obj": object()}
        return np.zeros(1, np.float32), 0.5, False, False, info

    def render(self):
        raise RuntimeError("render asked to raise")


class SpacesEnv(gymnasium.Env):
    """Every space kind in both spaces; observations are seeded samples, episodes 3 steps."""

    observation_space = spaces.Dict(
        OrderedDict(
            z_discrete=spaces.Discrete(3, start=-1),
            box=spaces.Box(np.array([-1.0, -np.inf]), np.array([1.0, np.inf]), (2,), np.float64),
            multi_discrete=spaces.MultiDiscrete([2, 3]),
            multi_binary=spaces.MultiBinary(4),
            tuple=spaces.Tuple([spaces.Discrete(2), spaces.Box(0, 255, (2, 2), np.uint8)]),
        )
    )
    action_space = spaces.Tuple(
        [
            spaces.Discrete(3),
            spaces.Box(-1.0, 1.0, (2,), np.float32),
            spaces.MultiDiscrete([2, 3]),
            spaces.MultiBinary(2),
            spaces.Dict(OrderedDict(arm=spaces.Box(-2.0, 2.0, (1,), np.float32), grip=spaces.Discrete(2))),
        ]
    )

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.observation_space.seed(int(self.np_random.integers(2**31)))
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        assert self.action_space.contains(action), action
        self.t += 1
        return self.observation_space.sample(), float(action[0]), self.t >= 3, False, {}


class SlowEnv(gymnasium.Env):
    """Each step takes half a second. In a server started with ENV_SERVER_TEST_GATE=PATH
    a step instead creates PATH.entered, then lasts until the file PATH exists (120 s at
    most), so that a test knows when the step is under way and decides when it ends."""

    observation_space = spaces.Discrete(1)
    action_space = spaces.Discrete(1)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        gate = os.environ.get("ENV_SERVER_TEST_GATE")
        if gate is None:
            time.sleep(0.5)
        else:
            Path(f"{gate}.entered").touch()
            deadline = time.monotonic() + 120
            while not os.path.exists(gate) and time.monotonic() < deadline:
                time.sleep(0.01)
        return 0, 0.0, False, False, {}


class BrokenBuildEnv(gymnasium.Env):
    def __init__(self):
        raise RuntimeError("cannot build")


gymnasium.register("test/Slow-v0", entry_point=SlowEnv)
gymnasium.register("test/BrokenBuild-v0", entry_point=BrokenBuildEnv)
gymnasium.register("test/Raising-v0", entry_point=RaisingEnv)
gymnasium.register("test/Spaces-v0", entry_point=SpacesEnv)
gymnasium.register("test/Hidden-v0", entry_point=SpacesEnv)  # never on the default allowlist
