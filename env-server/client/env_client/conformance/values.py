"""Values on the wire checked against their spaces: tensor forms, dtypes, shapes, kinds."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces as gym_spaces
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from .. import errors, spaces, tensors


class Failed(AssertionError):
    """A check found the server off the protocol."""


def expect(condition: Any, message: str) -> None:
    if not condition:
        raise Failed(message)


def tensor(obj: Any, where: str, form: str | None = None) -> np.ndarray:
    """A tensor the server wrote, decoded; form "data" or "b64" when the instance forces one."""
    try:
        array = tensors.decode(obj, where)
    except errors.Problem as e:
        raise Failed(f"{where}: not a valid tensor: {e} ({str(obj)[:200]})") from None
    if form is not None:
        expect(form in obj, f"{where}: tensor_encoding asked for {form}, got {sorted(obj)}")
    return array


def kinds(space: dict) -> set[str]:
    """Every space type in a Space JSON, nested ones included."""
    found = {space["type"]}
    inner = space.get("spaces")
    for sub in inner.values() if isinstance(inner, dict) else inner or []:
        found |= kinds(sub)
    return found


def conform(space: dict, value: Any, where: str, batch: int | None = None, form: str | None = None) -> None:
    """value is a value of space (a batch of `batch` values, for a vector instance)."""
    kind = space["type"]
    lead = [] if batch is None else [batch]
    if kind == "discrete":
        if batch is None:
            expect(type(value) is int, f"{where}: a discrete value must be a JSON integer, got {value!r}")
            return
        array = tensor(value, where, form)
        expect(
            array.dtype.kind in "iu" and list(array.shape) == lead,
            f"{where}: a batched discrete value must be an integer tensor {lead}, got "
            f"{array.dtype} {list(array.shape)}",
        )
        return
    if kind in ("box", "multi_discrete", "multi_binary"):
        array = tensor(value, where, form)
        shape = (
            space["shape"] if kind != "multi_discrete" else list(np.shape(tensor(space["nvec"], f"{where} space nvec")))
        )
        dtype = space.get("dtype", "int8")  # gymnasium's MultiBinary is int8
        expect(array.dtype.name == dtype, f"{where}: dtype {array.dtype} where the space has {dtype}")
        expect(
            list(array.shape) == lead + list(shape),
            f"{where}: shape {list(array.shape)} where the space has {lead + list(shape)}",
        )
        return
    if kind == "dict":
        expect(
            isinstance(value, dict) and list(value) == list(space["spaces"]),
            f"{where}: a dict value must have the keys {list(space['spaces'])} in order, got "
            f"{list(value) if isinstance(value, dict) else type(value).__name__}",
        )
        for key, sub in space["spaces"].items():
            conform(sub, value[key], f"{where}.{key}", batch, form)
        return
    if kind == "tuple":
        expect(
            isinstance(value, list) and len(value) == len(space["spaces"]),
            f"{where}: a tuple value must be a list of {len(space['spaces'])}, got {str(value)[:100]}",
        )
        for i, (sub, item) in enumerate(zip(space["spaces"], value)):
            conform(sub, item, f"{where}[{i}]", batch, form)
        return
    raise Failed(f"{where}: unknown space type {kind!r}")


def gym_space(space: dict, where: str) -> gym_spaces.Space:
    try:
        return spaces.from_json(space)
    except Exception as e:  # noqa: BLE001 - any way a Space JSON can be wrong
        raise Failed(f"{where}: not a valid Space: {type(e).__name__}: {e}") from None


class Actions:
    """Seeded actions of a space, in their JSON form, one at a time or batched."""

    def __init__(self, space: dict, seed: int) -> None:
        self.space = gym_space(space, "action_space")
        self.space.seed(seed)
        self.encode = spaces.encoder(self.space)

    def sample(self) -> Any:
        return self.space.sample()

    def json(self, value: Any) -> Any:
        return self.encode(value)

    def batch(self, values: list) -> Any:
        batched = batch_space(self.space, len(values))
        out = concatenate(self.space, values, create_empty_array(self.space, len(values)))
        return spaces.encoder(batched)(out)


def decoded(value: Any) -> Any:
    """A value's JSON with tensors decoded to arrays: what same() compares."""
    if isinstance(value, dict):
        if tensors.is_tensor(value):
            return tensors.decode(value, "value")
        return {k: decoded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [decoded(v) for v in value]
    return value


def same(a: Any, b: Any) -> bool:
    """Exact equality of decoded values: arrays by dtype, shape and bits (NaN equal to NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and a == b


def same_space(a: Any, b: Any) -> bool:
    """Whether two Space JSONs are one space: their tensors (low, high, nvec, start) compared
    decoded, whichever form each was written in, their members in any order (but a dict space's
    keys in theirs)."""
    return same(_space_meaning(a, "space"), _space_meaning(b, "space"))


def _space_meaning(space: Any, where: str) -> Any:
    if not isinstance(space, dict):
        return space
    meaning = {}
    for key in sorted(space):
        value = space[key]
        if key in ("low", "high", "nvec", "start") and isinstance(value, dict):
            value = tensor(value, f"{where}.{key}")
        elif key == "spaces" and isinstance(value, dict):
            value = {name: _space_meaning(sub, f"{where}.{name}") for name, sub in value.items()}
        elif key == "spaces" and isinstance(value, list):
            value = [_space_meaning(sub, f"{where}[{i}]") for i, sub in enumerate(value)]
        meaning[key] = value
    return meaning


def copy_of(value: Any, i: int) -> Any:
    """Copy i of a decoded batched value."""
    if isinstance(value, np.ndarray):
        return value[i]
    if isinstance(value, dict):
        return {k: copy_of(v, i) for k, v in value.items()}
    if isinstance(value, list):
        return [copy_of(v, i) for v in value]
    raise Failed(f"a batched value holds a {type(value).__name__}")


def same_copy(single: Any, batched: Any, space: dict) -> bool:
    """A single env's decoded value equals copy i of a vector's (copy_of): a discrete int
    against an integer scalar, arrays by dtype, shape and bits."""
    kind = space["type"]
    if kind == "discrete":
        return type(single) is int and isinstance(batched, np.integer) and int(batched) == single
    if kind == "dict":
        return all(same_copy(single[k], batched[k], s) for k, s in space["spaces"].items())
    if kind == "tuple":
        return all(same_copy(x, y, s) for x, y, s in zip(single, batched, space["spaces"]))
    return same(np.asarray(single), np.asarray(batched))
