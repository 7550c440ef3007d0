"""RobotGrasp-v0 and RobotGraspDiscrete-v0: pick a block off a table with a parallel-jaw gripper (MuJoCo).

The scene (``assets/grasp.xml``): a table with its top at z = 0, a gripper
whose grip point (between the fingertips) moves on three position-controlled
slide joints within x, y in [-0.15, 0.15] and z in [0.022, 0.2] (m), two
fingers (along x) that open up to 0.09 apart, a 0.05 m cube of 0.1 kg, and a
fixed camera ``front`` in front of the table looking down at it at about 60
degrees, the whole workspace in view.

One step is 25 physics steps of 2 ms (0.05 s). Actions:

- ``RobotGrasp-v0``: Box [-1, 1]^4. The first three set the grip point's
  target to where it is plus ``MOVE`` (0.02 m) times the entry, clipped to
  the workspace (the stiff controller gets there within the step); the
  fourth sets the fingers, -1 closed to +1 fully open (0.09 apart).
- ``RobotGraspDiscrete-v0``: Discrete(8), ``ACTIONS``: a full move along
  +x, -x, +y, -y, +z, -z (fingers as they were), or open, or close.

Observation, float32, 10 entries: grip point (x, y, z), finger gap, block
centre (x, y, z), block centre minus grip point. With ``observe_block=False``
only the first 4 (the gripper's own state): for learning from the camera,
where observation mode ``both`` puts the image beside them.

Each reset puts the gripper open at (0, 0, 0.15) and the block, unrotated,
at a uniform (x, y) in [-block_range, block_range]^2.

Reward, in [-1, 0]: ``(reach + grasp + lift) / 3 - 1`` with
``reach = 1 - tanh(10 * distance(grip point, block centre))``,
``grasp`` 1 while the block is held (both fingers touch it, their tips at
least ``HOLD_DEPTH`` below its top: the block between the fingers, not
under them), and ``lift`` the block's rise
over its resting height divided by ``lift_height`` (clipped to [0, 1]) while
grasped. Success (``info["is_success"]``, which terminates) is a grasped
block risen at least ``lift_height``. The reward is never positive so that
ending the episode by succeeding always pays: positive shaping would make
a policy that hovers by the block for the whole time limit better than one
that lifts it at once.

``render()`` is the ``front`` camera's RGB image, 84 x 84 unless ``width``
and ``height`` say otherwise (the server passes the size pixel mode asks for).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from gymnasium import spaces

# Headless rendering unless told otherwise (read when mujoco is first imported).
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv  # noqa: E402

MODEL = Path(__file__).parent / "assets" / "grasp.xml"
FRAME_SKIP = 25  # 25 x 2 ms = 0.05 s a step
MOVE = 0.02  # m of grip-point target motion per unit of action
START = (0.0, 0.0, 0.15)
BLOCK_HALF = 0.025
# How far below the block's top the fingertips must reach for a touch to be a
# hold. Without it, closed fingers pressed down on the block's top touch it with
# both and earned the grasp term: a resting point policies learned to stay in.
HOLD_DEPTH = 0.01
ACTIONS = ("+x", "-x", "+y", "-y", "+z", "-z", "open", "close")


class RobotGraspEnv(MujocoEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, block_range=0.1, lift_height=0.05, observe_block=True, render_mode=None, width=84, height=84):
        if not 0.0 <= block_range <= 0.12:
            raise ValueError(f"block_range must be in [0, 0.12] m (the workspace is +-0.15), got {block_range}")
        if not 0.01 <= lift_height <= 0.15:
            raise ValueError(f"lift_height must be in [0.01, 0.15] m, got {lift_height}")
        self.block_range = float(block_range)
        self.lift_height = float(lift_height)
        self.observe_block = bool(observe_block)
        size = 10 if self.observe_block else 4
        super().__init__(
            str(MODEL),
            FRAME_SKIP,
            spaces.Box(-np.inf, np.inf, (size,), np.float32),
            render_mode=render_mode,
            width=width,
            height=height,
        )
        self._camera = None  # made at the first render: state-only runs never make a GL context
        self._low, self._high = self.model.actuator_ctrlrange.T
        self._fingers = {self.model.geom(name).id for name in ("left_finger", "right_finger")}
        finger = self.model.geom("left_finger")
        # The fingertips' height below the grip point (both fingers are alike).
        self._tip_below_grip = self.model.site("grip").pos[2] - (finger.pos[2] - finger.size[2])
        self._block = self.model.geom("block").id
        self._block_qpos = self.model.joint("block").qposadr[0]

    def _set_action_space(self):
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        return self.action_space

    def reset_model(self):
        qpos = self.init_qpos.copy()
        qpos[:5] = [*START, self._high[3], self._high[4]]
        block_xy = self.np_random.uniform(-self.block_range, self.block_range, 2)
        qpos[self._block_qpos : self._block_qpos + 7] = [*block_xy, BLOCK_HALF, 1, 0, 0, 0]
        self.set_state(qpos, self.init_qvel)
        self.data.ctrl[:] = qpos[:5]
        return self._observe()

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        # The target is where the grip point is now, plus the move: no wind-up against the table or the block.
        ctrl = np.concatenate([self.data.qpos[:3] + MOVE * action[:3], self._high[3:] * (action[3] + 1) / 2])
        self.do_simulation(np.clip(ctrl, self._low, self._high), self.frame_skip)
        reward, info = self._evaluate()
        return self._observe(), reward, info["is_success"], False, info

    def _positions(self):
        """The grip point and the block centre."""
        return self.data.qpos[:3], self.data.qpos[self._block_qpos : self._block_qpos + 3]

    def _observe(self):
        grip, block = self._positions()
        gap = self.data.qpos[3] + self.data.qpos[4]
        parts = [grip, [gap], block, block - grip] if self.observe_block else [grip, [gap]]
        return np.concatenate(parts).astype(np.float32)

    def _touching_block(self):
        """The geoms in contact with the block."""
        return {
            g1 + g2 - self._block
            for g1, g2 in zip(self.data.contact.geom1, self.data.contact.geom2)
            if self._block in (g1, g2)
        }

    def _grasped(self, grip, block):
        tips_low = bool(grip[2] - self._tip_below_grip <= block[2] + BLOCK_HALF - HOLD_DEPTH)
        return tips_low and self._fingers <= self._touching_block()

    def _get_reset_info(self):  # MujocoEnv's hook for reset's info
        return self._evaluate()[1]

    def _evaluate(self):
        """The reward of the current state and the info: its terms and the success flag."""
        grip, block = self._positions()
        distance = float(np.linalg.norm(block - grip))
        grasped = self._grasped(grip, block)
        rise = float(block[2] - BLOCK_HALF)
        lift = float(np.clip(rise / self.lift_height, 0.0, 1.0)) if grasped else 0.0
        reach = 1.0 - float(np.tanh(10.0 * distance))
        reward = (reach + float(grasped) + lift) / 3.0 - 1.0
        return reward, {
            "distance": distance,
            "grasped": grasped,
            "block_rise": rise,
            "is_success": grasped and rise >= self.lift_height,
        }

    def render(self):
        if self._camera is None:
            self._camera = Camera(self.model, "front", self.width, self.height)
        return self._camera.render(self.data)

    def close(self):
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        super().close()


class Camera:
    """Offscreen RGB frames from one fixed camera of a model.

    Each frame binds this camera's GL context and releases it after, so any
    thread may render next: the server steps an instance on whichever worker
    thread is free, and gymnasium's MuJoCo renderer binds its context only
    once, on the thread that made it (frames rendered elsewhere come out black).
    """

    def __init__(self, model, camera, width, height):
        self._model = model
        self._gl = mujoco.GLContext(width, height)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        with self._gl.as_current():
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=100)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = model.camera(camera).id

    def render(self, data):
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        frame = np.empty((self._rect.height, self._rect.width, 3), np.uint8)
        with self._gl.as_current():
            mujoco.mjr_render(self._rect, self._scene, self._context)
            mujoco.mjr_readPixels(frame, None, self._rect, self._context)
        return np.ascontiguousarray(frame[::-1])  # OpenGL's rows run bottom-up

    def close(self):
        with self._gl.as_current():
            self._context.free()
        self._gl.free()


class RobotGraspDiscreteEnv(RobotGraspEnv):
    """Action i of ``ACTIONS``: moves keep the fingers' last setting."""

    def _set_action_space(self):
        self.action_space = spaces.Discrete(len(ACTIONS))
        return self.action_space

    def step(self, action):
        action = int(action)
        fingers = 2 * self.data.ctrl[3] / self._high[3] - 1  # the last finger setting, in [-1, 1]
        move = np.zeros(3)
        if action < 6:
            move[action // 2] = 1.0 if action % 2 == 0 else -1.0
        else:
            fingers = 1.0 if ACTIONS[action] == "open" else -1.0
        return super().step(np.array([*move, fingers]))
