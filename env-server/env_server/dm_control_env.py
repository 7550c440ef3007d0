"""A gymnasium.Env over a dm_control task: suite ``(domain, task)`` or ``("manipulation", name)``.

Spaces: the observation is a Dict of Boxes in observation_spec order with the
spec's dtypes (float64 for most, uint8 for camera images). Scalar entries
(shape ``()``) become shape ``(1,)``. Manipulation observations carry a leading
buffer axis of 1 (``front_close`` is ``(1, 84, 84, 3)``), which is dropped.
The action space is a float32 Box with the BoundedArraySpec's bounds.

dm_env steps map as: reward None -> 0.0; LAST with discount 0 -> terminated;
LAST with discount > 0 (the time limit) -> truncated; ``info["discount"]``
is the step's discount. ``max_episode_steps`` is time limit / control timestep.
"""

from __future__ import annotations

import inspect
import math
import os

import gymnasium
import numpy as np
from dm_env import specs
from gymnasium import spaces

# A server is headless: render offscreen with EGL unless told otherwise (read when
# dm_control or gymnasium's MuJoCo renderer first loads).
os.environ.setdefault("MUJOCO_GL", "egl")


def default_time_limit(domain: str, task: str) -> float:
    """The suite task's own default time limit in seconds (read from its signature, nothing built)."""
    from dm_control import suite

    return float(inspect.signature(getattr(suite, domain).SUITE[task]).parameters["time_limit"].default)


def _box(spec, drop_leading: bool) -> spaces.Box:
    shape = spec.shape[1:] if drop_leading else spec.shape
    shape = shape or (1,)
    if isinstance(spec, specs.BoundedArray):
        low, high = spec.minimum, spec.maximum
    else:
        low, high = -np.inf, np.inf
    return spaces.Box(np.broadcast_to(low, shape), np.broadcast_to(high, shape), shape, spec.dtype)


class DmControlEnv(gymnasium.Env):
    """``time_limit`` (seconds) applies to suite tasks; None keeps the task's default.
    Manipulation tasks have dm_control's fixed 10 s limit."""

    def __init__(
        self,
        domain: str,
        task: str,
        *,
        time_limit: float | None = None,
        render_height: int = 240,
        render_width: int = 320,
    ):
        self._domain, self._task = domain, task
        self._manipulation = domain == "manipulation"
        if not self._manipulation and time_limit is None:
            time_limit = default_time_limit(domain, task)
        self._time_limit = time_limit
        self._env = self._load()
        self._fresh = True
        limit = self._env._time_limit if self._manipulation else time_limit  # composer has no public accessor
        timestep = self._env.control_timestep()
        self.max_episode_steps = None if math.isinf(limit) else math.ceil(round(limit / timestep, 6))
        self.render_mode = "rgb_array"
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / timestep)}
        self._render_size = (render_height, render_width)

        obs_spec = self._env.observation_spec()
        self.observation_space = spaces.Dict(
            {name: _box(spec, self._manipulation) for name, spec in obs_spec.items()}, sort_keys=False
        )
        self._action_spec = self._env.action_spec()
        self.action_space = spaces.Box(
            np.broadcast_to(self._action_spec.minimum, self._action_spec.shape).astype(np.float32),
            np.broadcast_to(self._action_spec.maximum, self._action_spec.shape).astype(np.float32),
            dtype=np.float32,
        )

    def _load(self):
        if self._manipulation:
            from dm_control import manipulation

            return manipulation.load(self._task)
        from dm_control import suite

        return suite.load(self._domain, self._task, task_kwargs={"time_limit": self._time_limit})

    def _observation(self, observation) -> dict:
        return {
            name: np.asarray(observation[name], dtype=space.dtype).reshape(space.shape)
            for name, space in self.observation_space.items()
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            if self._manipulation and not self._fresh:
                # Composer tasks keep state across episodes (some shuffle brick orders in
                # place), so only a freshly loaded task replays a seed exactly.
                self._env.close()
                self._env = self._load()
            random = self._env.random_state if self._manipulation else self._env.task.random
            random.seed(int(self.np_random.integers(2**32)))  # the task's own RandomState
        self._fresh = False
        return self._observation(self._env.reset().observation), {}

    def step(self, action):
        spec = self._action_spec
        # Clip: the float32 bounds can lie just outside the spec's float64 ones.
        timestep = self._env.step(np.clip(np.asarray(action, dtype=spec.dtype), spec.minimum, spec.maximum))
        discount = float(timestep.discount)
        last = timestep.last()
        reward = 0.0 if timestep.reward is None else float(timestep.reward)
        return (
            self._observation(timestep.observation),
            reward,
            last and discount == 0.0,
            last and discount > 0.0,
            {"discount": discount},
        )

    def render(self):
        height, width = self._render_size
        return self._env.physics.render(height=height, width=width, camera_id=0)

    def close(self):
        if self._env is not None:
            self._env.close()
            self._env = None
