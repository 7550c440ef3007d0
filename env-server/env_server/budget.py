"""The server-wide budget: what all open instances may hold together.

Per-field limits alone let one request inside every one of them take the machine
down (16 copies of 1024 x 1024 frames stacked 16 deep are gigabytes). A create is
costed before it is built, from its request, and again once built, from its real
observation space; it is refused when it would take the totals past a cap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from . import errors

# A JSON step response carries the observation base64-encoded (4/3), and its framing:
# rewards, flags and info of up to 256 copies fit in FRAMING_BYTES.
ENCODED_PER_BYTE = 4 / 3
FRAMING_BYTES = 256 * 1024


@dataclass(frozen=True)
class Cost:
    observation_bytes: int = 0
    worker_processes: int = 0
    instances: int = 1

    def __add__(self, other: Cost) -> Cost:
        return Cost(
            self.observation_bytes + other.observation_bytes,
            self.worker_processes + other.worker_processes,
            self.instances + other.instances,
        )

    def __sub__(self, other: Cost) -> Cost:
        return Cost(
            self.observation_bytes - other.observation_bytes,
            self.worker_processes - other.worker_processes,
            self.instances - other.instances,
        )


NOTHING = Cost(0, 0, 0)


def space_bytes(space: spaces.Space) -> int:
    """Bytes one value of the space takes as arrays (a vector env's space: all copies)."""
    if isinstance(space, spaces.Dict):
        return sum(space_bytes(s) for s in space.spaces.values())
    if isinstance(space, spaces.Tuple):
        return sum(space_bytes(s) for s in space.spaces)
    shape = space.shape or ()
    itemsize = np.dtype(space.dtype).itemsize if space.dtype is not None else 8
    return math.prod(shape) * itemsize


def requested_cost(observation, copies: int, workers: int) -> Cost:
    """A create's cost as its request states it: the frames it asks for (a state part is
    not known before the env exists: the create costs it again once built)."""
    frame = 0
    if observation.mode != "state":
        channels = 1 if observation.grayscale else 3
        frame = observation.width * observation.height * channels * observation.frame_stack
    return Cost(frame * copies, workers)


class Budget:
    def __init__(
        self, max_observation_bytes: int, max_worker_processes: int, max_instances: int, max_response_bytes: int
    ) -> None:
        self.caps = Cost(max_observation_bytes, max_worker_processes, max_instances)
        self.max_response_bytes = max_response_bytes
        self.used = NOTHING

    def to_json(self) -> dict:
        return {
            name: {"cap": getattr(self.caps, name), "used": getattr(self.used, name)}
            for name in ("observation_bytes", "worker_processes", "instances")
        } | {"response_bytes": {"cap": self.max_response_bytes}}

    def reserve(self, cost: Cost) -> None:
        """Take cost out of the budget, or refuse: over_budget (413) when it could never
        fit, budget_full (429) when it fits once others are closed."""
        self._check_response(cost)
        for name in ("instances", "worker_processes", "observation_bytes"):
            want, cap = getattr(cost, name), getattr(self.caps, name)
            if want > cap:
                raise errors.OverBudget(
                    f"this create needs {want} {name.replace('_', ' ')}, more than the server's cap of {cap}",
                    budget=self._shown(cost),
                )
            if getattr(self.used, name) + want > cap:
                if name == "instances":
                    raise errors.TooManyInstances(f"{cap} instances are open", limit=cap)
                raise errors.BudgetFull(
                    f"this create needs {want} {name.replace('_', ' ')}; open instances "
                    f"hold {getattr(self.used, name)} of the cap of {cap}",
                    budget=self._shown(cost),
                )
        self.used = self.used + cost

    def release(self, cost: Cost) -> None:
        self.used = self.used - cost

    def _check_response(self, cost: Cost) -> None:
        encoded = _response_bytes(cost)
        if encoded > self.max_response_bytes:
            raise errors.OverBudget(
                f"a step would answer about {encoded} bytes of observations, more than the "
                f"server's response cap of {self.max_response_bytes}",
                budget=self._shown(cost),
            )

    def _shown(self, cost: Cost) -> dict:
        shown = self.to_json()
        for name in ("observation_bytes", "worker_processes", "instances"):
            shown[name]["requested"] = getattr(cost, name)
        shown["response_bytes"]["requested"] = _response_bytes(cost)
        return shown


def _response_bytes(cost: Cost) -> int:
    return int(cost.observation_bytes * ENCODED_PER_BYTE) + FRAMING_BYTES
