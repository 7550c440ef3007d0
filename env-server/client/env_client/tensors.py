"""numpy arrays <-> the Tensor JSON object of protocol/PROTOCOL.md."""

from __future__ import annotations

import base64
import binascii
import math
from typing import Any

import numpy as np

from . import errors

DTYPES = {
    name: np.dtype(name)
    for name in (
        "bool",
        "int8",
        "int16",
        "int32",
        "int64",
        "uint8",
        "uint16",
        "uint32",
        "uint64",
        "float16",
        "float32",
        "float64",
    )
}
_NAMES = {dtype: name for name, dtype in DTYPES.items()}  # dtype.name is slow on the hot path
INLINE_MAX = 32  # "auto" writes `data` up to this many elements, `b64` beyond
ENCODINGS = ("auto", "json", "base64")
B64_PIECE = 3 * 256 * 1024  # a multiple of 3, so pieces join into one base64 string

_NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}
_KEYS = {"dtype", "shape", "data", "b64"}
_KIND_NAMES = {
    "b": "booleans",
    "f": 'numbers or "inf", "-inf", "nan"',
    "i": "integers",
    "u": "integers",
}


def json_float(x: float) -> float | str:
    """A float as JSON: itself when finite, else "inf", "-inf" or "nan"."""
    if math.isfinite(x):
        return x
    return "nan" if x != x else ("inf" if x > 0 else "-inf")


def encode(array: np.ndarray, encoding: str = "auto") -> dict[str, Any]:
    dtype = array.dtype
    name = _NAMES.get(dtype) or dtype.name
    if encoding == "json" or (encoding == "auto" and array.size <= INLINE_MAX):
        data = array.ravel().tolist()
        if dtype.kind == "f" and not all(map(math.isfinite, data)):
            data = [json_float(x) for x in data]
        return {"dtype": name, "shape": list(array.shape), "data": data}
    raw = np.ascontiguousarray(array, dtype=dtype.newbyteorder("<")).tobytes()
    return {
        "dtype": name,
        "shape": list(array.shape),
        "b64": _b64(raw),
    }


def _b64(raw: bytes) -> str:
    """base64 in pieces when large: each piece holds the GIL, the event loop's too, for
    milliseconds (36 MiB in one piece held it for 220 ms)."""
    if len(raw) <= B64_PIECE:
        return base64.b64encode(raw).decode("ascii")
    view = memoryview(raw)
    return "".join(base64.b64encode(view[i : i + B64_PIECE]).decode("ascii") for i in range(0, len(raw), B64_PIECE))


def is_tensor(obj: Any) -> bool:
    """Whether obj is meant as a Tensor object (as opposed to a plain value)."""
    return type(obj) is dict and "dtype" in obj


def decode(obj: Any, field: str) -> np.ndarray:
    """A Tensor object back to an array; malformed ones are InvalidRequest at field."""
    if type(obj) is not dict:
        raise errors.InvalidRequest(f"{field} must be a tensor object", field=field)
    unknown = obj.keys() - _KEYS
    if unknown:
        name = sorted(unknown)[0]
        raise errors.InvalidRequest(f"unknown tensor member {name!r}", field=f"{field}.{name}")
    dtype = DTYPES.get(obj.get("dtype")) if type(obj.get("dtype")) is str else None
    if dtype is None:
        raise errors.InvalidRequest(f"{field}.dtype must be one of {', '.join(DTYPES)}", field=f"{field}.dtype")
    shape = obj.get("shape")
    if type(shape) is not list or not all(type(d) is int and d >= 0 for d in shape):
        raise errors.InvalidRequest(f"{field}.shape must be a list of non-negative integers", field=f"{field}.shape")
    count = math.prod(shape)
    if ("data" in obj) == ("b64" in obj):
        raise errors.InvalidRequest(f"{field} needs exactly one of data or b64", field=field)
    if "b64" in obj:
        return _from_b64(obj["b64"], dtype, shape, count, f"{field}.b64")
    data = obj["data"]
    if type(data) is not list:
        raise errors.InvalidRequest(f"{field}.data must be a list", field=f"{field}.data")
    if len(data) != count:
        raise errors.InvalidRequest(
            f"{field}.data has {len(data)} elements, shape {shape} needs {count}",
            field=f"{field}.data",
        )
    try:
        return from_scalars(data, dtype).reshape(shape)
    except ValueError as e:
        raise errors.InvalidRequest(f"{field}.data {e}", field=f"{field}.data") from None


def is_scalar_of(x: Any, kind: str) -> bool:
    """Whether the JSON scalar x may stand for an element of dtype kind (bool is no int)."""
    t = type(x)
    if kind == "b":
        return t is bool
    if kind == "f":
        return t is float or t is int or (t is str and x in _NONFINITE)
    return t is int


def from_scalars(data: list, dtype: np.dtype) -> np.ndarray:
    """A flat list of JSON scalars as an array of dtype; ValueError on a wrong kind or range."""
    kind = dtype.kind
    if not all(is_scalar_of(x, kind) for x in data):
        raise ValueError(f"must hold {_KIND_NAMES[kind]}")
    if kind == "b":
        return np.array(data, dtype=dtype)
    if kind == "f":
        wide = np.array([_NONFINITE[x] if type(x) is str else x for x in data], np.float64)
        with np.errstate(over="ignore"):
            array = wide.astype(dtype)
        if np.any(np.isinf(array) & ~np.isinf(wide)):
            raise ValueError(f"has a value too large for {dtype}")
        return array
    info = np.iinfo(dtype)
    if data and (min(data) < info.min or max(data) > info.max):
        raise ValueError(f"has a value outside the range of {dtype}")
    return np.array(data, dtype=dtype)


def _from_b64(text: Any, dtype: np.dtype, shape: list, count: int, field: str) -> np.ndarray:
    if type(text) is not str:
        raise errors.InvalidRequest(f"{field} must be a string", field=field)
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise errors.InvalidRequest(f"{field} is not valid base64", field=field) from None
    if len(raw) != count * dtype.itemsize:
        raise errors.InvalidRequest(
            f"{field} holds {len(raw)} bytes, shape {shape} of {dtype} needs {count * dtype.itemsize}",
            field=field,
        )
    if dtype.kind == "b" and raw and max(raw) > 1:
        raise errors.InvalidRequest(f"{field}: bool bytes must be 0 or 1", field=field)
    return np.frombuffer(raw, dtype=dtype.newbyteorder("<")).astype(dtype).reshape(shape)
