import base64

import numpy as np
import pytest
from env_server import errors, tensors


@pytest.mark.parametrize("dtype", list(tensors.DTYPES))
@pytest.mark.parametrize("encoding", ["json", "base64"])
def test_every_dtype_round_trips(dtype, encoding):
    rng = np.random.default_rng(0)
    array = rng.integers(0, 2, (3, 4)) if dtype == "bool" else rng.integers(0, 100, (3, 4))
    array = array.astype(dtype)
    obj = tensors.encode(array, encoding)
    assert obj["dtype"] == dtype and obj["shape"] == [3, 4]
    assert ("data" in obj) == (encoding == "json") and ("b64" in obj) == (encoding == "base64")
    back = tensors.decode(obj, "t")
    assert back.dtype == array.dtype and back.shape == array.shape
    np.testing.assert_array_equal(back, array)


def test_auto_uses_data_up_to_32_elements_then_b64():
    assert "data" in tensors.encode(np.zeros(32, np.float32))
    assert "b64" in tensors.encode(np.zeros(33, np.float32))
    assert "data" in tensors.encode(np.zeros((), np.int64))


def test_scalar_and_empty_shapes():
    scalar = tensors.encode(np.float64(2.5) * np.ones(()))
    assert scalar == {"dtype": "float64", "shape": [], "data": [2.5]}
    assert tensors.decode(scalar, "t").shape == ()
    empty = tensors.encode(np.zeros((0, 3), np.int32), "base64")
    assert tensors.decode(empty, "t").shape == (0, 3)


@pytest.mark.parametrize("encoding", ["json", "base64"])
def test_non_finite_floats(encoding):
    array = np.array([1.5, np.inf, -np.inf, np.nan], np.float32)
    obj = tensors.encode(array, encoding)
    if encoding == "json":
        assert obj["data"] == [1.5, "inf", "-inf", "nan"]
    np.testing.assert_array_equal(tensors.decode(obj, "t"), array)


def test_b64_is_little_endian_c_order_and_bool_one_byte():
    array = np.array([[1, 2], [3, 258]], np.uint16)
    raw = base64.b64decode(tensors.encode(array, "base64")["b64"])
    assert raw == bytes([1, 0, 2, 0, 3, 0, 2, 1])
    big_endian = array.astype(">u2")
    assert base64.b64decode(tensors.encode(big_endian, "base64")["b64"]) == raw
    flags = tensors.encode(np.array([True, False, True]), "base64")
    assert base64.b64decode(flags["b64"]) == b"\x01\x00\x01"
    fortran = np.asfortranarray(np.arange(6, dtype=np.int8).reshape(2, 3))
    assert base64.b64decode(tensors.encode(fortran, "base64")["b64"]) == bytes(range(6))


def test_decoded_arrays_are_writable():
    obj = tensors.encode(np.arange(40, dtype=np.float32))
    tensors.decode(obj, "t")[0] = 1.0


@pytest.mark.parametrize(
    "obj, field",
    [
        ([1, 2], "t"),
        ({"dtype": "complex64", "shape": [1], "data": [1]}, "t.dtype"),
        ({"shape": [1], "data": [1]}, "t.dtype"),
        ({"dtype": "int8", "shape": [-1], "data": []}, "t.shape"),
        ({"dtype": "int8", "shape": [True], "data": [1]}, "t.shape"),
        ({"dtype": "int8", "shape": 2, "data": [1, 2]}, "t.shape"),
        ({"dtype": "int8", "shape": [2], "data": [1]}, "t.data"),
        ({"dtype": "int8", "shape": [2], "data": [1, 2], "b64": "AQI="}, "t"),
        ({"dtype": "int8", "shape": [2]}, "t"),
        ({"dtype": "int8", "shape": [2], "data": [1, 2], "extra": 1}, "t.extra"),
        ({"dtype": "int8", "shape": [2], "data": [1, 2.5]}, "t.data"),
        ({"dtype": "int8", "shape": [1], "data": [300]}, "t.data"),
        ({"dtype": "int8", "shape": [1], "data": [True]}, "t.data"),
        ({"dtype": "bool", "shape": [1], "data": [1]}, "t.data"),
        ({"dtype": "float32", "shape": [1], "data": ["1.5"]}, "t.data"),
        ({"dtype": "float32", "shape": [1], "data": [[1.5]]}, "t.data"),
        ({"dtype": "float32", "shape": [1], "data": [1e300]}, "t.data"),
        ({"dtype": "int8", "shape": [2], "b64": "not base64!"}, "t.b64"),
        ({"dtype": "int8", "shape": [2], "b64": "AQ"}, "t.b64"),
        ({"dtype": "int16", "shape": [2], "b64": "AQI="}, "t.b64"),
        ({"dtype": "bool", "shape": [1], "b64": "Ag=="}, "t.b64"),
        ({"dtype": "int8", "shape": [1], "b64": 5}, "t.b64"),
    ],
)
def test_malformed_tensors_are_invalid_requests(obj, field):
    with pytest.raises(errors.InvalidRequest) as e:
        tensors.decode(obj, "t")
    assert e.value.extra["field"] == field


def test_json_float():
    assert tensors.json_float(1.25) == 1.25
    assert [tensors.json_float(x) for x in (float("inf"), float("-inf"), float("nan"))] == ["inf", "-inf", "nan"]


@pytest.mark.parametrize("extra", [-1, 0, 1, tensors.B64_PIECE + 2])
def test_large_arrays_encode_in_pieces_to_one_base64_string(extra):
    raw = np.random.default_rng(0).integers(0, 256, 2 * tensors.B64_PIECE + extra, np.uint8)
    encoded = tensors.encode(raw)
    assert encoded["b64"] == base64.b64encode(raw.tobytes()).decode("ascii")
    assert np.array_equal(tensors.decode(encoded, "observation"), raw)
