"""RobotGridWorld-v0: grid navigation with exact optimal action values (paper III-A).

Cells are ``(row, col)`` with row 0 at the top. Actions: 0 up (row - 1),
1 down (row + 1), 2 left (col - 1), 3 right (col + 1). A move into a wall or
off the grid leaves the robot where it is. With probability ``slip`` the
chosen action is replaced by one of the other three, uniformly.

Reward is 1.0 for the step that enters the goal (which ends the episode,
``terminated``) and 0.0 otherwise, so under discount gamma Q*(s, a) is the
discounted probability-weighted time to the goal: informative for gamma 0.9.
The time limit (``max_episode_steps``) is gymnasium's TimeLimit.

Observation: float32 ``[row / (rows - 1), col / (cols - 1)]`` in [0, 1]
(a coordinate is 0.0 when its side has a single cell).

The default layout is 10 x 10, start (0, 0), goal (9, 9), with two walls
that force an S-shaped path::

    S . . # . . . . . .
    . . . # . . . . . .
    . . . # . . . . . .
    . . . # . . # . . .
    . . . # . . # . . .
    . . . # . . # . . .
    . . . # . . # . . .
    . . . . . . # . . .
    . . . . . . # . . .
    . . . . . . # . . G
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
from gymnasium import spaces

ACTIONS = ("up", "down", "left", "right")
MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)])

DEFAULT_ROWS = 10
DEFAULT_COLS = 10
DEFAULT_WALLS = [[r, 3] for r in range(7)] + [[r, 6] for r in range(3, 10)]
DEFAULT_START = [0, 0]
DEFAULT_GOAL = [9, 9]

CELL_PX = 16
Q_STAR_TOLERANCE = 1e-10
SWEEP_CELLS = 200  # measured: a sweep of 180 cells took 39 µs, of 2,500 cells 315 µs
COLORS = {"free": (255, 255, 255), "wall": (60, 60, 60), "goal": (0, 190, 0), "robot": (30, 60, 230)}


class RobotGridWorldEnv(gymnasium.Env):
    """``start`` is a ``[row, col]`` cell, or ``[]`` for a uniformly random free non-goal cell each reset."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        rows=DEFAULT_ROWS,
        cols=DEFAULT_COLS,
        walls=DEFAULT_WALLS,
        start=DEFAULT_START,
        goal=DEFAULT_GOAL,
        slip=0.0,
        render_mode=None,
    ):
        if rows < 1 or cols < 1:
            raise ValueError(f"rows and cols must be >= 1, got {rows} x {cols}")
        if not 0.0 <= slip < 1.0:
            raise ValueError(f"slip must be in [0, 1), got {slip}")
        self.rows, self.cols, self.slip = rows, cols, float(slip)
        self.render_mode = render_mode
        walls = {self._cell("walls", w) for w in walls}
        self.goal = self._cell("goal", goal)
        if self.goal in walls:
            raise ValueError(f"goal {list(self.goal)} is a wall")

        # Free cells in row-major order; a state is an index into this list.
        self.cells = np.array(
            [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in walls], dtype=np.int64
        ).reshape(-1, 2)
        index = {tuple(cell): i for i, cell in enumerate(self.cells.tolist())}
        self.goal_index = index[self.goal]
        self.next_index = np.array(
            [[index.get((r + dr, c + dc), index[(r, c)]) for dr, dc in MOVES] for r, c in self.cells.tolist()],
            dtype=np.int64,
        )
        self.observations = (self.cells / [max(rows - 1, 1), max(cols - 1, 1)]).astype(np.float32)

        if len(start) == 0:
            self.start_index = None
            if len(self.cells) < 2:
                raise ValueError("a random start needs a free cell besides the goal")
        else:
            start = self._cell("start", start)
            if start not in index or start == self.goal:
                raise ValueError(f"start {list(start)} must be a free cell other than the goal")
            self.start_index = index[start]

        self.observation_space = spaces.Box(0.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.state = None

    def _cell(self, name, cell):
        if len(cell) != 2 or not (0 <= cell[0] < self.rows and 0 <= cell[1] < self.cols):
            raise ValueError(
                f"{name}: {list(cell)} is not a [row, col] cell of the {self.rows} x {self.cols} grid "
                "(pass walls, start and goal when changing rows or cols)"
            )
        return int(cell[0]), int(cell[1])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.start_index is None:
            choices = np.delete(np.arange(len(self.cells)), self.goal_index)
            self.state = int(self.np_random.choice(choices))
        else:
            self.state = self.start_index
        return self.observations[self.state].copy(), self._info()

    def step(self, action):
        action = int(action)
        if self.slip > 0.0 and self.np_random.random() < self.slip:
            action = (action + 1 + int(self.np_random.integers(3))) % 4
        self.state = int(self.next_index[self.state, action])
        at_goal = self.state == self.goal_index
        return self.observations[self.state].copy(), float(at_goal), at_goal, False, self._info()

    def _info(self):
        return {"cell": self.cells[self.state].tolist()}

    def q_star_work(self, gamma):
        """What Q* costs, in cell-sweeps: Q* is at most 1 and the error after k sweeps at most
        gamma^k, so k reaches the tolerance by log(tol) / log(gamma). A sweep costs as much
        as SWEEP_CELLS cells even on a small grid (numpy's per-call overhead)."""
        sweeps = 1 if gamma <= 0.0 else math.log(Q_STAR_TOLERANCE) / math.log(gamma) + 1
        return math.ceil(min(sweeps, 2.0**40)) * max(len(self.cells), SWEEP_CELLS)  # 2^40: never

    def q_star(self, gamma, max_work=None):
        """Exact Q* by value iteration (tolerance 1e-10); the goal is terminal, so its Q is 0.

        None when max_work cell-sweeps (q_star_work) did not reach the tolerance."""
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        max_sweeps = None if max_work is None else max_work // max(len(self.cells), SWEEP_CELLS)
        reward = (self.next_index == self.goal_index).astype(np.float64)
        mix = np.full((4, 4), self.slip / 3.0)  # mix[a, b] = P(action b is taken | a chosen)
        np.fill_diagonal(mix, 1.0 - self.slip)
        q = np.zeros((len(self.cells), 4))
        sweeps = 0
        while True:
            if max_sweeps is not None and sweeps >= max_sweeps:
                return None
            sweeps += 1
            v = q.max(axis=1)
            v[self.goal_index] = 0.0
            # new[s, a] = sum over taken actions b of P(b | a) (r(s, b) + gamma V(next(s, b))).
            new = (reward + gamma * v[self.next_index]) @ mix.T
            new[self.goal_index] = 0.0
            done = np.max(np.abs(new - q)) < Q_STAR_TOLERANCE
            q = new
            if done:
                break
        terminal = np.zeros(len(self.cells), dtype=bool)
        terminal[self.goal_index] = True
        return {
            "actions": list(ACTIONS),
            "observations": self.observations.copy(),
            "q": q,
            "cells": self.cells.copy(),
            "terminal": terminal,
        }

    def render(self):
        kinds = np.zeros((self.rows, self.cols), dtype=np.int64)  # 0 wall, 1 free, 2 goal, 3 robot
        kinds[tuple(self.cells.T)] = 1
        kinds[self.goal] = 2
        if self.state is not None:
            kinds[tuple(self.cells[self.state])] = 3
        palette = np.array([COLORS["wall"], COLORS["free"], COLORS["goal"], COLORS["robot"]], dtype=np.uint8)
        image = palette[kinds].repeat(CELL_PX, axis=0).repeat(CELL_PX, axis=1)
        return np.ascontiguousarray(image)
