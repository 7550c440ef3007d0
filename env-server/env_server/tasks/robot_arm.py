"""Robot2DReach-v0: a two-link planar arm reaching a random target (the paper's "Robot 2D task").

Geometry: the shoulder sits at the origin; both links are 0.1 long, so the
reach is 0.2. ``theta1`` is the first link's angle from the +x axis and
``theta2`` the second link's angle relative to the first; both turn freely.

Dynamics (one step is DT = 0.05 s): the action ``a`` in [-1, 1]^2 is a joint
velocity increment, ``omega <- clip(omega + 0.5 a, -4, 4)`` rad/s, then
``theta <- wrap(theta + DT omega)``.

Observation, float32, 10 entries: ``cos theta1, sin theta1, cos theta2,
sin theta2, omega1, omega2, target_x, target_y, target_x - tip_x,
target_y - tip_y``.

Each reset draws both angles uniformly in [-pi, pi), zero velocities, and a
target uniform over the annulus 0.05 <= r <= 0.19 (always reachable).

Reward: ``-distance(tip, target) - control_cost * |a|^2``. ``info["is_success"]``
is ``distance < success_threshold``. Episodes never terminate; they are
truncated by the time limit (100 steps by default). The arm has momentum, so
ending on first contact would reward flying through the target; without
termination the best policy reaches the target and stays there.
"""

from __future__ import annotations

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces

LINK = 0.1
DT = 0.05
SPEED_STEP = 0.5
MAX_SPEED = 4.0
TARGET_RADII = (0.05, 0.19)
IMAGE_PX = 200
PX_PER_M = IMAGE_PX / 2 / 0.22


class Robot2DReachEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / DT)}

    def __init__(self, success_threshold=0.01, control_cost=0.01, render_mode=None):
        if success_threshold <= 0 or control_cost < 0:
            raise ValueError("success_threshold must be > 0 and control_cost >= 0")
        self.success_threshold = float(success_threshold)
        self.control_cost = float(control_cost)
        self.render_mode = render_mode
        high = np.array([1, 1, 1, 1, MAX_SPEED, MAX_SPEED, 0.2, 0.2, 0.4, 0.4], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.theta = np.zeros(2)
        self.omega = np.zeros(2)
        self.target = np.array([LINK, LINK])

    def joints(self):
        """Elbow and fingertip positions."""
        elbow = LINK * np.array([np.cos(self.theta[0]), np.sin(self.theta[0])])
        angle = self.theta.sum()
        return elbow, elbow + LINK * np.array([np.cos(angle), np.sin(angle)])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.theta = self.np_random.uniform(-np.pi, np.pi, 2)
        self.omega = np.zeros(2)
        radius = np.sqrt(self.np_random.uniform(TARGET_RADII[0] ** 2, TARGET_RADII[1] ** 2))
        angle = self.np_random.uniform(-np.pi, np.pi)
        self.target = radius * np.array([np.cos(angle), np.sin(angle)])
        obs, distance = self._observe()
        return obs, self._info(distance)

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.omega = np.clip(self.omega + SPEED_STEP * action, -MAX_SPEED, MAX_SPEED)
        self.theta = (self.theta + DT * self.omega + np.pi) % (2 * np.pi) - np.pi
        obs, distance = self._observe()
        reward = -distance - self.control_cost * float(np.sum(action**2))
        return obs, reward, False, False, self._info(distance)

    def _observe(self):
        to_target = self.target - self.joints()[1]
        angles = np.stack([np.cos(self.theta), np.sin(self.theta)], axis=1).ravel()
        obs = np.concatenate([angles, self.omega, self.target, to_target]).astype(np.float32)
        return obs, float(np.linalg.norm(to_target))

    def _info(self, distance):
        return {"distance": distance, "is_success": distance < self.success_threshold}

    def render(self):
        image = np.full((IMAGE_PX, IMAGE_PX, 3), 255, dtype=np.uint8)

        def px(point):
            return int(round(IMAGE_PX / 2 + point[0] * PX_PER_M)), int(round(IMAGE_PX / 2 - point[1] * PX_PER_M))

        center = px((0.0, 0.0))
        cv2.circle(image, center, int(2 * LINK * PX_PER_M), (225, 225, 225), 1)
        elbow, tip = self.joints()
        cv2.line(image, center, px(elbow), (40, 80, 200), 4)
        cv2.line(image, px(elbow), px(tip), (40, 80, 200), 4)
        for point in (center, px(elbow)):
            cv2.circle(image, point, 4, (0, 0, 0), -1)
        radius = max(3, int(self.success_threshold * PX_PER_M))
        cv2.circle(image, px(self.target), radius, (220, 40, 40), -1)  # on top: always visible
        return image
