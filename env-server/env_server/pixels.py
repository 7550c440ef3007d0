"""Observation wrappers for CreateInstance.observation (catalog.ObservationConfig).

Applied in this order:

1. ``flatten`` (Dict observations only; others pass through): the numeric
   entries, raveled in key order, become one float32 Box; uint8 entries with
   two or more axes are images and stay apart, giving Dict
   ``{"state": Box, "pixels": image}`` (several images keep their own names).
2. ``mode`` ``pixels``: the rendered RGB frame, resized to ``height x width``
   (OpenCV area interpolation) and, with ``grayscale``, converted to one
   channel: uint8 ``[height, width, 3]`` or ``[height, width]``. ``both``:
   Dict ``{"state": the observation so far, "pixels": that image}``.
3. ``frame_stack = k > 1``: gymnasium's FrameStackObservation, a leading axis
   of k on every array of the observation (padded with the reset observation).

The pixel wrapper renders the env with ``render()``, so the env must have been
made with ``render_mode="rgb_array"`` (the catalog refuses pixels otherwise).
It does not use gymnasium's AddRenderObservation: that one merges the frame into
a Dict observation instead of nesting the state under "state", and it resets and
renders the env at construction to learn the frame's shape.
"""

from __future__ import annotations

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation

from . import errors


def wrap(env: gymnasium.Env, config) -> gymnasium.Env:
    if config.flatten and isinstance(env.observation_space, spaces.Dict):
        env = FlattenDict(env)
    if config.mode != "state":
        env = RenderedPixels(env, config.height, config.width, config.grayscale, keep_state=config.mode == "both")
    if config.frame_stack > 1:
        env = FrameStackObservation(env, config.frame_stack)
    return env


def is_image(space: spaces.Space) -> bool:
    return isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) >= 2


class FlattenDict(gymnasium.ObservationWrapper):
    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        space = env.observation_space
        if not all(isinstance(sub, spaces.Box) for sub in space.values()):
            raise errors.InvalidRequest(f"flatten needs a Dict of Boxes, got {space}", field="observation.flatten")
        self._numeric = [key for key, sub in space.items() if not is_image(sub)]
        self._images = [key for key, sub in space.items() if is_image(sub)]
        flat = spaces.Box(
            np.concatenate([space[key].low.ravel() for key in self._numeric]).astype(np.float32),
            np.concatenate([space[key].high.ravel() for key in self._numeric]).astype(np.float32),
            dtype=np.float32,
        )
        self._names = ["pixels"] if len(self._images) == 1 else self._images
        if self._images:
            self.observation_space = spaces.Dict(
                {"state": flat, **{name: space[key] for name, key in zip(self._names, self._images)}}, sort_keys=False
            )
        else:
            self.observation_space = flat

    def observation(self, observation):
        flat = np.concatenate([np.asarray(observation[key], dtype=np.float32).ravel() for key in self._numeric])
        if not self._images:
            return flat
        return {"state": flat, **{name: observation[key] for name, key in zip(self._names, self._images)}}


class RenderedPixels(gymnasium.ObservationWrapper):
    def __init__(self, env: gymnasium.Env, height: int, width: int, grayscale: bool, keep_state: bool):
        super().__init__(env)
        self._size = (height, width)
        self._grayscale = grayscale
        self._keep_state = keep_state
        image = spaces.Box(0, 255, (height, width) if grayscale else (height, width, 3), np.uint8)
        if keep_state:
            self.observation_space = spaces.Dict({"state": env.observation_space, "pixels": image}, sort_keys=False)
        else:
            self.observation_space = image

    def observation(self, observation):
        frame = np.ascontiguousarray(self.env.render())  # renderers may return flipped views
        if frame.shape[:2] != self._size:
            frame = cv2.resize(frame, self._size[::-1], interpolation=cv2.INTER_AREA)
        if self._grayscale:
            frame = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        return {"state": observation, "pixels": frame} if self._keep_state else frame
