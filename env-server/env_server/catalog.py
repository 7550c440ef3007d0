"""The environments the server offers: ids, declared kwargs, and how to make them (docs/INTERNALS.md).

Ids: any id in gymnasium's registry (the project's tasks and plugins register
there at import; a request never names a module to import), dm_control suite
tasks as ``dm_control/<domain>/<task>`` and manipulation tasks as
``dm_control/manipulation/<name>``, each only when on the allowlist. Only the
ids in DECLARED take kwargs.
"""

from __future__ import annotations

import copy
import fnmatch
import functools
import math
from dataclasses import dataclass
from typing import Any

import gymnasium
from gymnasium.envs.registration import load_env_creator
from gymnasium.wrappers import TimeLimit

from . import errors, pixels
from .dm_control_env import DmControlEnv, default_time_limit
from .tasks import grid_world

INF = float("inf")


@dataclass(frozen=True)
class KwargSpec:
    """``minimum``/``maximum`` (inclusive) bound numbers, and each element of a list or cell."""

    type: str  # "int" | "float" | "bool" | "str" | "int_list" | "float_list" | "cells"
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None

    def to_json(self) -> dict:
        out = {"type": self.type, "default": copy.deepcopy(self.default), "description": self.description}
        for name in ("minimum", "maximum"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        if self.choices is not None:
            out["choices"] = list(self.choices)
        return out

    def resolve(self, name: str, value: Any) -> Any:
        """The value checked and normalised (ints become floats for float kinds); raises InvalidKwargs."""
        if self.type == "cells":
            if not _is_list(value) or not all(_is_list(cell) and len(cell) == 2 for cell in value):
                raise errors.InvalidKwargs(f"kwargs.{name} must be a list of [row, col] pairs", field=f"kwargs.{name}")
            return [[self._scalar(name, "int", x) for x in cell] for cell in value]
        if self.type in ("int_list", "float_list"):
            if not _is_list(value):
                raise errors.InvalidKwargs(f"kwargs.{name} must be a list", field=f"kwargs.{name}")
            return [self._scalar(name, self.type[:-5], x) for x in value]
        value = self._scalar(name, self.type, value)
        if self.choices is not None and value not in self.choices:
            raise errors.InvalidKwargs(
                f"kwargs.{name} = {value!r} is not one of {list(self.choices)}", field=f"kwargs.{name}"
            )
        return value

    def _scalar(self, name: str, kind: str, value: Any) -> Any:
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {
            "bool": isinstance(value, bool),
            "str": isinstance(value, str),
            "int": number and isinstance(value, int),
            "float": number,
        }[kind]
        if not ok:
            raise errors.InvalidKwargs(f"kwargs.{name}: {value!r} is not a {kind}", field=f"kwargs.{name}")
        if kind == "float":
            value = float(value)
            if not math.isfinite(value):
                raise errors.InvalidKwargs(f"kwargs.{name}: {value!r} is not finite", field=f"kwargs.{name}")
        if kind in ("int", "float"):
            if self.minimum is not None and value < self.minimum:
                raise errors.InvalidKwargs(
                    f"kwargs.{name}: {value!r} is below the minimum {self.minimum}", field=f"kwargs.{name}"
                )
            if self.maximum is not None and value > self.maximum:
                raise errors.InvalidKwargs(
                    f"kwargs.{name}: {value!r} is above the maximum {self.maximum}", field=f"kwargs.{name}"
                )
        return value


def _is_list(value: Any) -> bool:
    return isinstance(value, (list, tuple))


@dataclass(frozen=True)
class ObservationConfig:
    mode: str = "state"  # "state" | "pixels" | "both"
    width: int = 84
    height: int = 84
    grayscale: bool = False
    frame_stack: int = 1
    flatten: bool = False


@dataclass(frozen=True)
class EnvEntry:
    id: str
    source: str  # "gymnasium" | "dm_control" | "project"
    description: str
    kwargs: dict[str, KwargSpec]
    heavy: bool
    supports_pixels: bool
    has_q_star: bool
    reward_range: tuple[float, float] = (-INF, INF)
    # Its calls take microseconds: they run on the event loop, where a thread hop would
    # cost more than the call (only code of gymnasium's and this project's, never a plugin).
    inline: bool = False

    def summary(self) -> dict:
        return {
            "id": self.id,
            "source": self.source,
            "description": self.description,
            "kwargs": {name: spec.to_json() for name, spec in self.kwargs.items()},
            "supports_pixels": self.supports_pixels,
            "has_q_star": self.has_q_star,
        }

    def validate_kwargs(self, kwargs: dict) -> dict:
        for name in kwargs:
            if name not in self.kwargs:
                declared = ", ".join(self.kwargs) or "none"
                raise errors.InvalidKwargs(
                    f"{self.id} declares no kwarg {name!r} (declared: {declared})", field=f"kwargs.{name}"
                )
        return {
            name: spec.resolve(name, kwargs[name]) if name in kwargs else copy.deepcopy(spec.default)
            for name, spec in self.kwargs.items()
        }

    def make(self, kwargs: dict, observation: ObservationConfig) -> gymnasium.Env:
        if observation.mode != "state" and not self.supports_pixels:
            raise errors.PixelsUnsupported(f"{self.id} cannot render rgb_array frames", env_id=self.id)
        try:
            env = self._construct(kwargs, observation)
        except (TypeError, ValueError, AssertionError) as e:
            raise errors.InvalidKwargs(f"{self.id} rejected kwargs {kwargs}: {e}", field="kwargs") from e
        try:
            return pixels.wrap(env, observation)
        except BaseException:
            env.close()
            raise

    def _construct(self, kwargs: dict, observation: ObservationConfig) -> gymnasium.Env:
        wants_pixels = observation.mode != "state"
        if self.source == "dm_control":
            _, domain, task = self.id.split("/")
            size = {"render_height": observation.height, "render_width": observation.width} if wants_pixels else {}
            return DmControlEnv(domain, task, **kwargs, **size)
        kwargs = dict(kwargs)
        options = {"max_episode_steps": kwargs.pop("max_episode_steps", None)}
        if self.supports_pixels:
            options["render_mode"] = "rgb_array"
        if wants_pixels and _is_mujoco(self.id):
            # Render at the requested size instead of rendering 480 x 480 and shrinking it.
            options.update(width=observation.width, height=observation.height)
        return gymnasium.make(self.id, **options, **kwargs)


def episode_limit(env: gymnasium.Env) -> int | None:
    """The time limit in steps: gymnasium's TimeLimit, else a dm_control task's own; None if none."""
    while isinstance(env, gymnasium.Wrapper):
        if isinstance(env, TimeLimit):
            return env._max_episode_steps  # TimeLimit keeps it only privately
        env = env.env
    return getattr(env, "max_episode_steps", None)


def _float(default, description, minimum=None, maximum=None):
    return KwargSpec("float", default, description, minimum, maximum)


def _bool(default, description):
    return KwargSpec("bool", default, description)


def _steps(default):
    return KwargSpec("int", default, "time limit in steps (then truncated)", 1, 100_000)


# id -> (description, declared kwargs). Other registered ids take no kwargs.
DECLARED: dict[str, tuple[str, dict[str, KwargSpec]]] = {
    "CartPole-v1": (
        "Balance a pole on a cart by pushing it left or right; +1 per step.",
        {
            "sutton_barto_reward": _bool(False, "reward 0 per step and -1 on failure instead of +1 per step"),
        },
    ),
    "LunarLander-v3": (
        "Land a lander on the pad (Box2D); 8-d state, 4 discrete engine actions.",
        {
            "continuous": _bool(False, "continuous Box(2) engine throttles instead of 4 discrete actions"),
            "gravity": _float(-10.0, "gravity (strictly between -12 and 0)", -11.99, -0.01),
            "enable_wind": _bool(False, "apply wind and turbulence"),
            "wind_power": _float(15.0, "maximum linear wind force", 0.0, 20.0),
            "turbulence_power": _float(1.5, "maximum rotational turbulence", 0.0, 2.0),
        },
    ),
    "BipedalWalker-v3": (
        "Walk a 4-joint biped forward over terrain (Box2D).",
        {
            "hardcore": _bool(False, "terrain with ladders, stumps and pitfalls"),
        },
    ),
    "Pendulum-v1": (
        "Swing a pendulum up and keep it upright; continuous torque.",
        {
            "g": _float(10.0, "gravitational acceleration", 0.0, 30.0),
        },
    ),
    "Reacher-v5": (
        "MuJoCo two-link arm reaching a random target.",
        {
            "frame_skip": KwargSpec("int", 2, "MuJoCo steps per env step", 1, 10),
            "reward_dist_weight": _float(1.0, "weight of the distance term", 0.0, 10.0),
            "reward_control_weight": _float(1.0, "weight of the control cost", 0.0, 10.0),
        },
    ),
    "RobotGridWorld-v0": (
        "Grid navigation (paper III-A): Discrete(4) up/down/left/right, observation normalised "
        "[row, col], reward 1 on entering the goal (terminal) else 0, exact Q* by value iteration.",
        {
            "rows": KwargSpec("int", grid_world.DEFAULT_ROWS, "grid rows", 1, 50),
            "cols": KwargSpec("int", grid_world.DEFAULT_COLS, "grid columns", 1, 50),
            "walls": KwargSpec(
                "cells", grid_world.DEFAULT_WALLS, "wall cells [row, col] (the default is for the 10 x 10 grid)", 0, 49
            ),
            "start": KwargSpec(
                "int_list",
                grid_world.DEFAULT_START,
                "start cell [row, col], or [] for a random free cell each reset",
                0,
                49,
            ),
            "goal": KwargSpec("int_list", grid_world.DEFAULT_GOAL, "goal cell [row, col]", 0, 49),
            "slip": _float(0.0, "probability that one of the other three actions is taken instead", 0.0, 0.99),
            "max_episode_steps": _steps(100),
        },
    ),
    "Robot2DReach-v0": (
        "Two-link planar arm (links 0.1) reaching a random target; Box(2) joint velocity increments, "
        "reward -distance - control cost, info is_success within the threshold; no termination.",
        {
            "success_threshold": _float(0.01, "distance counted as success", 0.001, 0.1),
            "control_cost": _float(0.01, "weight of |action|^2 in the reward", 0.0, 1.0),
            "max_episode_steps": _steps(100),
        },
    ),
    **{
        env_id: (
            f"Parallel-jaw gripper picking a block off a table (MuJoCo, 'front' camera); {actions}, "
            "reward (reach + grasp + lift) / 3 - 1, terminated on info is_success (block held up).",
            {
                "block_range": _float(0.1, "the block starts at a uniform (x, y) in [-r, r]^2 (m)", 0.0, 0.12),
                "lift_height": _float(0.05, "rise of the held block counted as success (m)", 0.01, 0.15),
                "observe_block": _bool(
                    True,
                    "observation has the block's position (false: only the "
                    "gripper's 4 entries, for learning from pixels in mode both)",
                ),
                "max_episode_steps": _steps(50),
            },
        )
        for env_id, actions in [
            ("RobotGrasp-v0", "Box(4) grip-point moves and finger opening"),
            ("RobotGraspDiscrete-v0", "Discrete(8) moves along +-x, +-y, +-z, open, close"),
        ]
    },
}

PROJECT_IDS = ("RobotGridWorld-v0", "Robot2DReach-v0", "RobotGrasp-v0", "RobotGraspDiscrete-v0")
REWARD_RANGES = {"RobotGridWorld-v0": (0.0, 1.0), "RobotGrasp-v0": (-1.0, 0.0), "RobotGraspDiscrete-v0": (-1.0, 0.0)}

INLINE_MODULES = (
    "gymnasium.envs.classic_control.",
    "gymnasium.envs.toy_text.",
    "env_server.tasks.grid_world:",
    "env_server.tasks.robot_arm:",
)
DEFAULT_ALLOWLIST: list[str] = [
    "CartPole-v1",
    "LunarLander-v3",
    "BipedalWalker-v3",
    "Pendulum-v1",
    "Reacher-v5",
    *PROJECT_IDS,
    "dm_control/*",
]


def _creator(env_id: str):
    """The registered class or function, importing its module; None when that fails (make reports it)."""
    entry_point = gymnasium.spec(env_id).entry_point
    try:
        return load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    except (ImportError, AttributeError):
        return None


def _is_mujoco(env_id: str) -> bool:
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    creator = _creator(env_id)
    return isinstance(creator, type) and issubclass(creator, MujocoEnv)


def _gymnasium_entry(env_id: str) -> EnvEntry:
    spec = gymnasium.spec(env_id)
    description, kwargs = DECLARED.get(env_id, (f"gymnasium {env_id} ({spec.entry_point})", {}))
    creator = _creator(env_id)
    render_modes = getattr(creator, "metadata", {}).get("render_modes", [])
    return EnvEntry(
        id=env_id,
        source="project" if env_id in PROJECT_IDS else "gymnasium",
        description=description,
        kwargs=kwargs,
        heavy=_is_mujoco(env_id) or any(word in str(spec.entry_point).lower() for word in ("mujoco", "box2d")),
        supports_pixels="rgb_array" in render_modes,
        has_q_star=hasattr(creator, "q_star"),
        reward_range=REWARD_RANGES.get(env_id, (-INF, INF)),
        inline=str(spec.entry_point).startswith(INLINE_MODULES),
    )


@functools.cache
def _dm_control_ids() -> frozenset[str]:
    from dm_control import manipulation, suite

    return frozenset(
        [f"dm_control/{domain}/{task}" for domain, task in suite.ALL_TASKS]
        + [f"dm_control/manipulation/{name}" for name in manipulation.ALL]
    )


def _dm_control_entry(env_id: str) -> EnvEntry:
    _, domain, task = env_id.split("/")
    if domain == "manipulation":
        vision = "; observation adds an 84 x 84 uint8 'front_close' camera image" if task.endswith("_vision") else ""
        description, kwargs = f"dm_control manipulation task {task} (Jaco arm, 10 s episodes{vision})", {}
    else:
        from dm_control import suite

        doc = (getattr(suite, domain).SUITE[task].__doc__ or "").strip().splitlines()
        summary = doc[0].removeprefix("Returns ").rstrip(".") if doc else ""
        description = f"dm_control suite {domain}/{task}: {summary}"
        limit = default_time_limit(domain, task)
        # The lqr tasks have no time limit (an infinite default is not JSON); they declare none.
        kwargs = (
            {}
            if math.isinf(limit)
            else {
                "time_limit": _float(
                    limit, "episode length in seconds (steps = time_limit / control timestep)", 0.01, 10_000.0
                )
            }
        )
    return EnvEntry(
        id=env_id,
        source="dm_control",
        description=description,
        kwargs=kwargs,
        heavy=True,
        supports_pixels=True,
        has_q_star=False,
    )


class Catalog:
    def __init__(self, allowlist: list[str] = DEFAULT_ALLOWLIST):
        self.allowlist = list(allowlist)
        self._entries: dict[str, EnvEntry] = {}

    def _allowed(self, env_id: str) -> bool:
        return any(fnmatch.fnmatchcase(env_id, pattern) for pattern in self.allowlist)

    def ids(self) -> list[str]:
        return sorted(i for i in {*gymnasium.registry, *_dm_control_ids()} if self._allowed(i))

    def get(self, env_id: str) -> EnvEntry:
        if env_id not in self._entries:
            if not self._allowed(env_id):
                raise errors.UnknownEnv(f"{env_id!r} is not on this server's allowlist", env_id=env_id)
            if env_id in gymnasium.registry:
                self._entries[env_id] = _gymnasium_entry(env_id)
            elif env_id in _dm_control_ids():
                self._entries[env_id] = _dm_control_entry(env_id)
            else:
                raise errors.UnknownEnv(f"no env {env_id!r} is registered", env_id=env_id)
        return self._entries[env_id]
