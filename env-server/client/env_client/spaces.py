"""gymnasium spaces <-> Space JSON, value encoders and validating action decoders."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from . import errors, tensors

ARRAY_SPACES = (spaces.Box, spaces.MultiDiscrete, spaces.MultiBinary)
# Which tensor dtype kinds may stand for a space of a given kind; widths are cast.
_KINDS_ACCEPTED = {"f": "fiu", "i": "iu", "u": "iu", "b": "b"}
_SCALAR_NAMES = {"f": "a number", "i": "an integer", "u": "an integer", "b": "a boolean"}


def to_json(space: spaces.Space) -> dict[str, Any]:
    if isinstance(space, spaces.Discrete):
        return {"type": "discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        return {
            "type": "box",
            "shape": list(space.shape),
            "dtype": space.dtype.name,
            "low": tensors.encode(space.low),
            "high": tensors.encode(space.high),
        }
    if isinstance(space, spaces.MultiDiscrete):
        return {
            "type": "multi_discrete",
            "nvec": tensors.encode(space.nvec),
            "start": tensors.encode(space.start),
            "dtype": space.dtype.name,
        }
    if isinstance(space, spaces.MultiBinary):
        return {"type": "multi_binary", "shape": list(space.shape)}
    if isinstance(space, spaces.Dict):
        return {"type": "dict", "spaces": {k: to_json(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Tuple):
        return {"type": "tuple", "spaces": [to_json(s) for s in space.spaces]}
    raise TypeError(f"no JSON form for {space!r}")


def from_json(obj: dict[str, Any]) -> spaces.Space:
    kind = obj["type"]
    if kind == "discrete":
        return spaces.Discrete(obj["n"], start=obj.get("start", 0))
    if kind == "box":
        low = tensors.decode(obj["low"], "low")
        high = tensors.decode(obj["high"], "high")
        return spaces.Box(low, high, shape=tuple(obj["shape"]), dtype=obj["dtype"])
    if kind == "multi_discrete":
        nvec = tensors.decode(obj["nvec"], "nvec")
        start = tensors.decode(obj["start"], "start")
        return spaces.MultiDiscrete(nvec, dtype=obj["dtype"], start=start)
    if kind == "multi_binary":
        shape = obj["shape"]
        return spaces.MultiBinary(shape[0] if len(shape) == 1 else shape)  # as gymnasium's n
    if kind == "dict":
        # an OrderedDict, so gymnasium keeps the key order instead of sorting
        return spaces.Dict(OrderedDict((k, from_json(s)) for k, s in obj["spaces"].items()))
    if kind == "tuple":
        return spaces.Tuple([from_json(s) for s in obj["spaces"]])
    raise ValueError(f"unknown space type {kind!r}")


def encoder(space: spaces.Space, encoding: str = "auto") -> Callable[[Any], Any]:
    """A function turning values of space into their JSON form."""
    if isinstance(space, spaces.Discrete):
        return int
    if isinstance(space, ARRAY_SPACES):
        dtype = space.dtype
        return lambda v: tensors.encode(np.asarray(v, dtype=dtype), encoding)
    if isinstance(space, spaces.Dict):
        parts = [(k, encoder(s, encoding)) for k, s in space.spaces.items()]
        return lambda v: {k: enc(v[k]) for k, enc in parts}
    if isinstance(space, spaces.Tuple):
        parts = [encoder(s, encoding) for s in space.spaces]
        return lambda v: [enc(x) for enc, x in zip(parts, v)]
    raise TypeError(f"no JSON form for {space!r}")


def decoder(space: spaces.Space) -> Callable[[Any, str], Any]:
    """A function (json, field) -> value of space, raising errors.InvalidAction."""
    if isinstance(space, spaces.Discrete):
        return _discrete_decoder(space)
    if isinstance(space, ARRAY_SPACES):
        return _array_decoder(space)
    if isinstance(space, spaces.Dict):
        return _dict_decoder(space)
    if isinstance(space, spaces.Tuple):
        return _tuple_decoder(space)
    raise TypeError(f"no JSON form for {space!r}")


def _invalid(space: spaces.Space, field: str, value: Any, reason: str, detail: str):
    return errors.InvalidAction(f"{field} {detail}", field=field, value=value, reason=reason, space=to_json(space))


def _discrete_decoder(space: spaces.Discrete):
    low, high = int(space.start), int(space.start + space.n - 1)

    def decode(obj, field):
        if type(obj) is not int:
            raise _invalid(space, field, obj, "wrong_type", "must be an integer")
        if not low <= obj <= high:
            raise _invalid(space, field, obj, "out_of_bounds", f"= {obj} is outside [{low}, {high}]")
        return obj

    return decode


def _array_decoder(space):
    dtype, shape = space.dtype, space.shape
    if isinstance(space, spaces.Box):
        low, high = space.low, space.high
    elif isinstance(space, spaces.MultiDiscrete):
        low, high = space.start, space.start + space.nvec - 1
    else:
        low, high = np.zeros(shape, dtype), np.ones(shape, dtype)
    accepted = _KINDS_ACCEPTED[dtype.kind]
    wide = np.dtype({"f": np.float64, "i": np.int64, "u": np.uint64, "b": np.bool_}[dtype.kind])

    def decode(obj, field):
        if tensors.is_tensor(obj):
            array = tensors.decode(obj, field)
            if array.dtype.kind not in accepted:
                raise _invalid(space, field, obj, "wrong_type", f"is a {array.dtype} tensor, expected {dtype}")
            if array.shape != shape:
                raise _invalid(
                    space, field, obj, "wrong_shape", f"has shape {list(array.shape)}, expected {list(shape)}"
                )
        else:
            array = _plain(obj, field, shape, wide, space)
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            i = _first(~np.isfinite(array))
            raise _invalid(
                space, field + _index(i, shape), tensors.json_float(array[i].item()), "not_finite", "is not finite"
            )
        below, above = array < low, array > high
        if below.any() or above.any():
            i = _first(below | above)
            side, name, bound = ("below", "low", low[i]) if below[i] else ("above", "high", high[i])
            value = array[i].item()
            raise _invalid(
                space,
                field + _index(i, shape),
                value,
                "out_of_bounds",
                f"= {value} is {side} the {name} {bound.item()}",
            )
        return array.astype(dtype, copy=False)

    return decode


def _plain(obj, field, shape, wide, space) -> np.ndarray:
    """A JSON number or nested list read as an array (of a wide dtype) of the given shape."""
    try:
        got = _nested_shape(obj)
    except RecursionError:  # nested deeper than any space
        got = None
    if got is None or tuple(got) != shape:
        detail = "is ragged" if got is None else f"has shape {got}, expected {list(shape)}"
        raise _invalid(space, field, obj, "wrong_shape", detail)
    flat: list = []
    _flatten(obj, flat)
    for k, x in enumerate(flat):
        if not tensors.is_scalar_of(x, wide.kind):
            i = np.unravel_index(k, shape)
            raise _invalid(space, field + _index(i, shape), x, "wrong_type", f"must be {_SCALAR_NAMES[wide.kind]}")
    try:
        return tensors.from_scalars(flat, wide).reshape(shape)
    except ValueError as e:
        raise _invalid(space, field, obj, "out_of_bounds", str(e)) from None


def _nested_shape(obj) -> list[int] | None:
    """The shape of a nested list (a scalar has []); None when ragged."""
    if type(obj) is not list:
        return []
    inner = [_nested_shape(x) for x in obj]
    if any(s is None or s != inner[0] for s in inner):
        return None
    return [len(obj)] + (inner[0] if inner else [])


def _flatten(obj, out: list) -> None:
    if type(obj) is list:
        for x in obj:
            _flatten(x, out)
    else:
        out.append(obj)


def _first(mask: np.ndarray) -> tuple:
    return np.unravel_index(int(np.argmax(mask)), mask.shape)


def _index(i: tuple, shape: tuple) -> str:
    return "".join(f"[{int(k)}]" for k in i) if shape else ""


def _dict_decoder(space: spaces.Dict):
    parts = {k: decoder(s) for k, s in space.spaces.items()}

    def decode(obj, field):
        if type(obj) is not dict or tensors.is_tensor(obj):
            raise _invalid(space, field, obj, "wrong_type", f"must be an object with keys {list(parts)}")
        if obj.keys() != parts.keys():
            name = next(iter((obj.keys() - parts.keys()) or (parts.keys() - obj.keys())))
            detail = "is missing" if name in parts else "is not a key of the dict space"
            raise _invalid(space, f"{field}.{name}", obj.get(name), "wrong_shape", detail)
        return {k: dec(obj[k], f"{field}.{k}") for k, dec in parts.items()}

    return decode


def _tuple_decoder(space: spaces.Tuple):
    parts = [decoder(s) for s in space.spaces]

    def decode(obj, field):
        if type(obj) is not list:
            raise _invalid(space, field, obj, "wrong_type", f"must be an array of {len(parts)} values")
        if len(obj) != len(parts):
            raise _invalid(space, field, obj, "wrong_shape", f"has {len(obj)} values, expected {len(parts)}")
        return tuple(dec(x, f"{field}[{i}]") for i, (dec, x) in enumerate(zip(parts, obj)))

    return decode
